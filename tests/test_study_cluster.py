"""`rt-target study --cluster`: the same work units on a local Dask cluster of worker
processes give the study.json of the process pool (wall-clock figures aside)."""

import json
import os

import pytest

from rt_target.apps.study.cluster import code_fingerprint, without_timing
from rt_target.cli import main
from rt_target.core.errors import UsageError

distributed = pytest.importorskip("distributed")
SMALL = ["study", "--seeds", "1", "--noise", "clean", "--no-margins", "--methods", "default"]


def _comparable(path):
    doc = json.loads(path.read_text())
    for key in ("generated", "workers"):  # when it ran and on what
        doc["study"].pop(key)
    return without_timing(doc)


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        yield c


def test_a_study_on_a_local_dask_cluster_equals_the_process_pools(cluster, tmp_path, capsys):
    assert main([*SMALL, "--out", str(tmp_path / "pool"), "--workers", "2"]) == 0
    assert main([*SMALL, "--out", str(tmp_path / "dask"), "--cluster", cluster.scheduler_address]) == 0
    assert "on the Dask cluster at tcp://" in capsys.readouterr().err
    pool, dask = _comparable(tmp_path / "pool" / "study.json"), _comparable(tmp_path / "dask" / "study.json")
    assert set(pool["cases"]) == {"clean/classic", "clean/mpc/default"}  # something was compared
    assert dask == pool


def test_the_comparison_leaves_out_only_the_wall_clock():
    doc = {"a": {"wall_s": 1.0, "tau_r": 0.356, "realtime_ratio": 9.8}, "prefix_wall_s": 2.0, "b": [1, {"wall_s": 3}]}
    assert without_timing(doc) == {"a": {"tau_r": 0.356}, "b": [1, {}]}


def test_no_scheduler_at_the_address_is_one_line(monkeypatch):
    import rt_target.apps.study.cluster as cluster_module

    monkeypatch.setattr(cluster_module, "CONNECT_TIMEOUT_S", 1)
    with pytest.raises(UsageError, match=r"--cluster tcp://127.0.0.1:9: no Dask scheduler answered"):
        with cluster_module.cluster_executor("tcp://127.0.0.1:9"):
            pass


def test_a_worker_running_other_code_is_refused(cluster, monkeypatch):
    import rt_target.apps.study.cluster as cluster_module

    # Each process says its own pid: no worker's answer is this process's.
    monkeypatch.setattr(cluster_module, "code_fingerprint", lambda: f"{os.getpid()}-{code_fingerprint()}")
    with pytest.raises(UsageError, match="runs other code than this rt-target"):
        with cluster_module.cluster_executor(cluster.scheduler_address):
            pass
