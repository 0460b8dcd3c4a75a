"""Arbitrary input never escapes as anything but ValueError: no panic
(RuntimeError), no TypeError from deep inside, no crash."""

import copy

from hypothesis import HealthCheck, given, settings, strategies as st

from ctls import radar

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=12), inner, max_size=4),
    max_leaves=20,
)

BASE = [radar.simulate(seed=1), radar.simulate(seed=2, dim=3, scans=2, references=1, ghost_rate=0.05)]


def leaves(value, path=()):
    """Every path into a nested dict/list."""
    yield path
    if isinstance(value, dict):
        for k, v in value.items():
            yield from leaves(v, path + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from leaves(v, path + (i,))


def replaced(case, path, new):
    if not path:
        return new
    case = copy.deepcopy(case)
    node = case
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = new
    return case


def solved_or_refused(case, **options):
    try:
        out = radar.locate(case, **options)
    except ValueError:  # NotIdentifiable included
        return
    assert isinstance(out, dict) and "diagnostics" in out


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(json_values)
def test_arbitrary_json_values(value):
    solved_or_refused(value)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from([0, 1]), st.data(), json_values)
def test_a_case_with_one_field_replaced(which, data, new):
    base = BASE[which]
    path = data.draw(st.sampled_from(list(leaves(base))))
    case = replaced(base, path, new)
    solved_or_refused(case)
    solved_or_refused(case, loss="huber", residuals=True)


@settings(max_examples=50, deadline=None)
@given(st.lists(json_values, max_size=6))
def test_a_batch_of_anything_answers_each_case(values):
    out = radar.locate_batch(values + [BASE[0]], jobs=2)
    assert len(out) == len(values) + 1
    assert all(set(o) == {"error"} or "diagnostics" in o for o in out)
    assert "diagnostics" in out[-1]
