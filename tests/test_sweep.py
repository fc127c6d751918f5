"""Sweeps: the dask.distributed backend gives the same cells and bytes as joblib."""

import pytest

from treegen.errors import TreegenError
from treegen.sweep import run_sweep, sweep_cells

TINY = {"rollout_episodes": 3, "rollout_steps": 80, "dagger_iters": 1, "validation_episodes": 2, "max_depth": 3}


def test_dask_local_cluster_matches_joblib_byte_for_byte(tmp_path):
    pytest.importorskip("dask.distributed")
    from dask.distributed import Client, LocalCluster

    import treegen.sweep as sweep

    kw = dict(grid="default-seeds", seeds=2, episodes=2, base=TINY)
    md_joblib = run_sweep(tmp_path / "joblib", jobs=1, **kw)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        md_dask = run_sweep(tmp_path / "dask", backend="dask", scheduler=cluster.scheduler_address, **kw)
        with Client(cluster.scheduler_address) as c:
            assert len(c.scheduler_info()["workers"]) == 1  # the cells really ran on the cluster's worker
    assert md_dask == md_joblib
    for name in ("sweep.json", "sweep.md"):
        assert (tmp_path / "dask" / name).read_bytes() == (tmp_path / "joblib" / name).read_bytes()
    assert len(sweep_cells("default-seeds", 2)) == 3 and sweep.BACKENDS == ("joblib", "dask")


def test_unknown_backend_and_stray_scheduler_are_refused(tmp_path):
    with pytest.raises(TreegenError, match="unknown sweep backend 'ray'"):
        run_sweep(tmp_path, backend="ray")
    with pytest.raises(TreegenError, match="--scheduler needs --backend dask"):
        run_sweep(tmp_path, scheduler="tcp://127.0.0.1:1")


def test_set_parses_typed_settings_and_refuses_bad_ones():
    from treegen.sweep import parse_settings

    assert parse_settings(["leaves=affine", "max-depth=3", "viper=true", "perturb_push=0.5"]) == {
        "leaves": "affine", "max_depth": 3, "viper": True, "perturb_push": 0.5}
    with pytest.raises(TreegenError, match="expected FIELD=VALUE"):
        parse_settings(["colour=red"])
    with pytest.raises(TreegenError, match="is not a int"):
        parse_settings(["max_depth=deep"])
    with pytest.raises(TreegenError, match="--leaves="):
        parse_settings(["leaves=cubic"])
