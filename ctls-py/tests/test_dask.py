"""The Dask recipe of docs/python.md on a local cluster of two worker
processes: the same results as one process."""

import json
import re

from conftest import ROOT
from ctls import radar



def test_the_documented_recipe_runs_on_two_worker_processes():
    doc = (ROOT / "docs" / "python.md").read_text()
    recipe = re.findall(r"```python\n(.*?)```", doc, flags=re.S)[1]
    assert "LocalCluster(n_workers=2" in recipe
    scope = {"__name__": "docs_dask"}
    exec(compile(recipe, "docs/python.md", "exec"), scope)
    assert len(scope["results"]) == 400
    assert all(r["diagnostics"]["converged"] for r in scope["results"])


def test_json_lines_through_a_bag(tmp_path):
    import dask.bag as db
    from dask.distributed import Client, LocalCluster

    cases = [radar.simulate(seed=s) for s in range(60)]
    lines = [json.dumps(c) for c in cases]
    lines[17] = "{not json"
    path = tmp_path / "cases.jsonl"
    path.write_text("\n".join(lines) + "\n")

    def solve(part):
        return radar.locate_batch([line.rstrip("\n") for line in part], jobs=1)

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        bag = db.read_text(str(path), blocksize=20_000)
        assert bag.npartitions > 1
        results = bag.map_partitions(solve).compute()
        assert len(client.scheduler_info()["workers"]) == 2
    assert results == radar.locate_batch([l.rstrip("\n") for l in lines])
    assert set(results[17]) == {"error"}
