"""The GIL is released while Rust solves: other Python threads run."""

import threading

from ctls import radar


def test_other_threads_run_during_a_batch():
    # A Python thread counts while the main thread runs a batch. With the
    # GIL held for the whole call the counter could only move at its two
    # ends (a handful of switch intervals); released, it moves throughout.
    # The batch takes far longer than one 5 ms switch interval, so the
    # counts are orders of magnitude apart either way.
    cases = [radar.simulate(seed=s) for s in range(400)]
    during = []
    stop = threading.Event()
    started = threading.Event()
    counter = [0]

    def count():
        started.set()
        while not stop.is_set():
            counter[0] += 1

    t = threading.Thread(target=count)
    t.start()
    started.wait()
    before = counter[0]
    results = radar.locate_batch(cases, jobs=1)
    during.append(counter[0] - before)
    stop.set()
    t.join()
    assert all(r["diagnostics"]["converged"] for r in results)
    assert during[0] > 10_000, during


def test_two_threads_solve_at_once_and_agree():
    cases = [radar.simulate(seed=s) for s in range(200)]
    expected = radar.locate_batch(cases, jobs=1)
    out = {}

    def run(name, part):
        out[name] = [radar.locate(c) for c in part]

    threads = [threading.Thread(target=run, args=(i, cases[i::2])) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert out[0] == expected[0::2] and out[1] == expected[1::2]
