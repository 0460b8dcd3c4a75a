"""ctls.radar against the command line: the same numbers to the last bit,
the same messages, the same batch semantics."""

import copy
import json

import numpy as np
import pytest

import ctls
from ctls import radar
from conftest import dumps, without_location

# Seeded cases of every kind the contract has: version 1 (delays, range
# sums, random geometry), version 2 (3D, missing data, tracks with
# references, geodetic frame in compass degrees, ghosts).
CASES = [
    dict(seed=1),
    dict(seed=2, ranges=True),
    dict(scenario="random", seed=3, transmitters=6, targets=5),
    dict(seed=4, dim=3, altitude="measured"),
    dict(seed=5, missing_rate=0.1, noise_spread=3.0),
    dict(seed=6, dim=3, scans=3, references=1),
    dict(seed=7, dim=3, geodetic=(48.1, 11.6, 500.0), degrees=True, compass=True),
    dict(seed=8, ghost_rate=0.05),
]


@pytest.mark.parametrize("options", CASES, ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()))
def test_locate_equals_the_command_line(cli, options):
    case = radar.simulate(**options)
    code, out, err = cli(["locate"], dumps(case))
    assert code in (0, 1), err
    expected = json.loads(out)
    assert radar.locate(case) == expected
    assert radar.locate(dumps(case)) == expected
    assert radar.locate(dumps(case).encode()) == expected


@pytest.mark.parametrize(
    "flags,options",
    [
        (["--estimator", "ml"], dict(estimator="ml")),
        (["--estimator", "pipeline"], dict(estimator="pipeline")),
        (["--paper"], dict(paper=True)),
        (["--doa-form", "tan", "--weighting", "frobenius"], dict(doa_form="tan", weighting="frobenius")),
        (["--refinement", "eliminate-range"], dict(refinement="eliminate-range")),
        (["--loss", "huber", "--residuals"], dict(loss="huber", residuals=True)),
        (["--loss", "cauchy", "--loss-scale", "3"], dict(loss="cauchy", loss_scale=3.0)),
    ],
)
def test_options_are_the_command_lines(cli, flags, options):
    case = radar.simulate(seed=11, ghost_rate=0.05 if "loss" in options else 0.0)
    code, out, err = cli(["locate", *flags], dumps(case))
    assert code in (0, 1), err
    assert radar.locate(case, **options) == json.loads(out)


def test_simulate_writes_what_the_command_line_writes(cli):
    for args, options in [
        (["--scenario", "paper", "--seed", "0"], dict(seed=0)),
        (["--scenario", "paper", "--seed", "3", "--truth"], dict(seed=3, truth=True)),
        (["--scenario", "random", "--seed", "4", "--targets", "3", "--ranges"],
         dict(scenario="random", seed=4, targets=3, ranges=True)),
        (["--scenario", "paper", "--seed", "5", "--dim", "3", "--geodetic", "48.1,11.6,500", "--truth"],
         dict(seed=5, dim=3, geodetic=[48.1, 11.6, 500], truth=True)),
    ]:
        code, out, err = cli(["simulate", *args])
        assert code == 0, err
        assert radar.simulate(**options) == json.loads(out)


def test_crlb_equals_the_command_line(cli):
    for options in [dict(seed=3), dict(seed=4, dim=3, altitude="exact"), dict(seed=5, dim=3, scans=2, references=1)]:
        case = radar.simulate(truth=True, **options)
        code, out, err = cli(["crlb"], dumps(case))
        assert code == 0, err
        assert radar.crlb(case) == json.loads(out)


def test_non_convergence_is_a_result(cli):
    # Delays with 1 ms of noise: the pipeline alone, without its fallback,
    # stops short of its tolerances (the command line exits 1); the answer
    # still comes back, with converged false.
    case = radar.simulate(seed=1, tdoa_std=1e-3)
    code, out, err = cli(["locate", "--estimator", "pipeline", "--no-fallback"], dumps(case))
    assert code == 1, err
    result = radar.locate(case, estimator="pipeline", fallback=False)
    assert result == json.loads(out)
    assert result["diagnostics"]["converged"] is False


def test_numpy_values_inside_a_case():
    case = radar.simulate(seed=12)
    as_arrays = copy.deepcopy(case)
    as_arrays["transmitters"] = np.array(case["transmitters"])
    for t in as_arrays["targets"]:
        t["tdoa"] = np.array(t["tdoa"])
        t["azimuth"] = np.float64(t["azimuth"])
    assert radar.locate(as_arrays) == radar.locate(case)


def _mutations():
    """Bad inputs, each a function of a good case, with the field the
    message must name."""
    def drop(key):
        return lambda c: {k: v for k, v in c.items() if k != key}

    def set_(path, value):
        def f(c):
            c = copy.deepcopy(c)
            node = c
            for k in path[:-1]:
                node = node[k]
            node[path[-1]] = value
            return c
        return f

    return [
        ("missing transmitters", drop("transmitters"), "missing field `transmitters`"),
        ("missing noise", drop("noise"), "missing field `noise`"),
        ("string azimuth", set_(["targets", 0, "azimuth"], "north"), "targets[0].azimuth: invalid type"),
        ("short tdoa", set_(["targets", 1, "tdoa"], [1e-6, 2e-6]), "targets[1]"),
        ("negative noise", set_(["noise", "azimuth_std"], -0.1), "noise.azimuth_std"),
        ("zero noise", set_(["noise", "tdoa_std"], 0.0), "noise.tdoa_std"),
        ("bad bias model", set_(["bias_model"], {"azimuth": "per_scan"}), "bias_model.azimuth: unknown variant"),
        ("per_track without tracks", set_(["bias_model"], {"azimuth": "per_track"}), "targets[0].track: is required"),
        ("unknown angle unit", set_(["angles"], {"unit": "grad"}), "angles.unit: unknown variant"),
        ("unknown azimuth zero", set_(["angles"], {"azimuth": "cw_from_east"}), "angles.azimuth: unknown variant"),
        ("reference of the wrong dimension", set_(["targets", 0, "known_position"], [1.0, 2.0, 3.0]),
         "targets[0].known_position"),
        ("one transmitter short", set_(["transmitters", 0], [1.0]), "transmitters[0]"),
        ("geodetic latitude out of range",
         lambda c: {**c, "frame": {"type": "geodetic"}, "receiver": [91.0, 11.0, 500.0]}, "receiver"),
        ("a list", lambda c: [c], "input: invalid type: sequence"),
        ("a number", lambda c: 42, "input: invalid type"),
        ("negative speed of light", set_(["speed_of_light"], -3e8), "speed_of_light"),
        ("transmitters on a line with the receiver",
         set_(["transmitters"], [[1000.0 + 3000.0 * i, 0.0] for i in range(10)]), "not identifiable"),
    ]


@pytest.mark.parametrize("name,mutate,field", _mutations(), ids=[m[0] for m in _mutations()])
def test_bad_input_raises_the_command_lines_message(cli, name, mutate, field):
    bad = mutate(radar.simulate(seed=13))
    code, out, err = cli(["locate"], dumps(bad))
    assert code == 2 and out == ""
    message = err.strip().removeprefix("error: ")
    assert field in message
    kind = ctls.NotIdentifiable if message.startswith("not identifiable") else ValueError
    with pytest.raises(kind) as raised:
        radar.locate(bad)
    assert without_location(str(raised.value)) == without_location(message)
    if kind is ValueError:
        assert not isinstance(raised.value, ctls.NotIdentifiable)


def test_not_identifiable_is_a_value_error():
    assert issubclass(ctls.NotIdentifiable, ValueError)


def test_bad_options_raise():
    case = radar.simulate(seed=14)
    with pytest.raises(ValueError, match="^estimator: 'fast' is not one of default, pipeline, ml$"):
        radar.locate(case, estimator="fast")
    with pytest.raises(ValueError, match="^unknown option `estimater`, expected one of `estimator`"):
        radar.locate(case, estimater="ml")
    with pytest.raises(ValueError, match="loss_scale: needs --loss huber or cauchy"):
        radar.locate(case, loss_scale=2.0)
    with pytest.raises(ValueError, match="jobs: must be at least 1"):
        radar.locate_batch([case], jobs=0)
    with pytest.raises(ValueError, match="^unknown option `colour`"):
        radar.simulate(colour="red")
    with pytest.raises(ValueError, match="--ghost-rate must lie in"):
        radar.simulate(ghost_rate=2.0)
    with pytest.raises(ValueError, match=r"^noise\.azimuth_std: must be a finite number, got NaN$"):
        radar.locate({**case, "noise": {"azimuth_std": float("nan"), "tdoa_std": 1e-10}})


def test_every_option_is_accepted_with_the_command_lines_default(cli):
    # The options and defaults come from the declaration the command line
    # reads: each one passed at its default changes nothing, and no
    # option at all is the command line's no option.
    defaults = radar.option_defaults()
    assert set(defaults) == {"locate", "simulate"}
    code, out, err = cli(["simulate"], "")
    assert code == 0, err
    plain_case = radar.simulate()
    assert plain_case == json.loads(out)
    for name, value in defaults["simulate"].items():
        assert radar.simulate(**{name: value}) == plain_case, name
    case = radar.simulate(seed=3)
    plain = radar.locate(case)
    for name, value in defaults["locate"].items():
        assert radar.locate(case, **{name: value}) == plain, name
    assert radar.locate_batch([case], **defaults["locate"]) == [plain]


def test_batch_equals_the_command_lines_batch(cli):
    cases = [radar.simulate(seed=s) for s in range(40)]
    cases[7] = {"receiver": [0, 0]}
    cases[21] = "not json"
    lines = "\n".join(c if isinstance(c, str) else dumps(c) for c in cases) + "\n"
    code, out, err = cli(["locate", "--batch", "--jobs", "2"], lines)
    assert code == 2
    expected = [json.loads(line) for line in out.splitlines()]
    for jobs in (None, 1, 2):
        got = radar.locate_batch(cases, jobs=jobs)
        assert len(got) == len(cases)
        for g, e in zip(got, expected):
            if "error" in e:
                assert set(g) == {"error"}
                assert without_location(g["error"]) == without_location(e["error"])
            else:
                assert g == e


def test_batch_of_nothing_and_of_unconvertible_cases():
    assert radar.locate_batch([]) == []
    good = radar.simulate(seed=15)
    out = radar.locate_batch([good, {"receiver": object()}, good])
    assert out[0] == out[2] == radar.locate(good)
    assert out[1] == {"error": "receiver: a object is not a JSON value"}
