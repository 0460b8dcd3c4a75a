"""The type stubs match the compiled module, and the package type-checks."""

import subprocess
import sys


def run(*args):
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True)


def test_native_stubs_match_the_module():
    # stubtest imports ctls._native and compares every name, parameter and
    # default with ctls/_native.pyi.
    p = run("mypy.stubtest", "ctls._native")
    assert p.returncode == 0, p.stdout + p.stderr


def test_the_package_type_checks():
    p = run("mypy", "-p", "ctls")
    assert p.returncode == 0, p.stdout + p.stderr
