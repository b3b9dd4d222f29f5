"""Campaign engines: in process, a LocalCluster and a `dask scheduler` + `dask worker`s give one table;
a worker killed mid-campaign loses no row."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from pam_control.compiled import kernel_path
from pam_tools.campaign import cli
from pam_tools.campaign.engine import DaskEngine, InProcessEngine
from pam_tools.campaign.schema import load_campaign
from pam_tools.campaign.table import read_table
from test.conftest import CONFIG

BIN = Path(sys.executable).parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def campaign_file(tmp_path: Path, values: int, duration_s: float = 1.0) -> Path:
    masses = [round(-0.2 + 0.4 * i / max(values - 1, 1), 6) for i in range(values)]
    body = {
        "name": "engines",
        "duration_s": duration_s,
        "seed": 2,
        "rigs": {
            "single_pam": {"file": str(CONFIG / "single_pam.yaml"), "controllers": ["pid"]},
            "ankle": {"file": str(CONFIG / "ankle.yaml"), "controllers": ["computed_torque_pid"]},
        },
        "cases": {
            "mass": {"perturb": {"plant.params.*mass_kg": {"mode": "relative", "values": masses}}},
            "spread": {
                "samples": 2,
                "perturb": {"plant.params.*": {"mode": "relative", "distribution": "normal", "std": 0.05}},
            },
        },
    }
    path = tmp_path / f"engines_{values}.yaml"
    path.write_text(yaml.safe_dump({"campaign": body}))
    return path


@pytest.fixture
def dask_cluster(tmp_path: Path):
    """`dask scheduler` and two `dask worker` processes (no nanny: a killed worker stays dead)."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    logs = tmp_path / "dask_logs"
    logs.mkdir()
    processes = [
        subprocess.Popen(
            [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            stdout=subprocess.DEVNULL,
            stderr=(logs / "scheduler.log").open("w"),
            env=env,
            start_new_session=True,
        )
    ]
    for i in range(2):
        processes.append(
            subprocess.Popen(
                [
                    str(BIN / "dask"),
                    "worker",
                    address,
                    "--nthreads",
                    "1",
                    "--no-nanny",
                    "--no-dashboard",
                    "--name",
                    f"w{i}",
                ],
                stdout=subprocess.DEVNULL,
                stderr=(logs / f"worker{i}.log").open("w"),
                env=env,
                start_new_session=True,
            )
        )
    try:
        yield address, processes[1:]
    finally:
        for process in processes:  # our own processes, each by its id; they hold nothing to save
            if process.poll() is None:
                process.send_signal(signal.SIGKILL)
        for process in processes:
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


def wait_for_workers(address: str, count: int) -> None:
    from distributed import Client

    with Client(address, timeout="20s") as client:
        client.wait_for_workers(count, timeout=30)


@pytest.mark.slow
def test_in_process_local_cluster_and_scheduler_give_identical_tables(tmp_path: Path, dask_cluster) -> None:
    address, _workers = dask_cluster
    campaign = load_campaign(campaign_file(tmp_path, 3))
    tables = {}
    cli.run_campaign(campaign, tmp_path / "inprocess", InProcessEngine(), progress=False)
    tables["inprocess"] = (tmp_path / "inprocess" / "results.csv").read_text()
    local = DaskEngine(workers=2)
    try:
        assert local.workers == 2
        cli.run_campaign(campaign, tmp_path / "local", local, progress=False)
    finally:
        local.close()
    tables["local"] = (tmp_path / "local" / "results.csv").read_text()
    wait_for_workers(address, 2)
    code = cli.main(["run", str(campaign.path), "--out", str(tmp_path / "cluster"), "--scheduler", address, "--quiet"])
    assert code == 0
    tables["cluster"] = (tmp_path / "cluster" / "results.csv").read_text()
    assert len(tables["inprocess"].splitlines()) == 1 + 2 * (3 + 2)
    assert tables["local"] == tables["inprocess"]
    assert tables["cluster"] == tables["inprocess"]
    rows = read_table(tmp_path / "inprocess" / "results.csv")
    assert {r["status"] for r in rows} == {"ok"}
    # how each row was computed: single PAM and ankle have no compiled loop (pam_loop.fastloop)
    assert {r["kernel_loop"] for r in rows} == {f"{kernel_path()}/python"}


@pytest.mark.slow
def test_worker_killed_mid_campaign_loses_no_row(tmp_path: Path, dask_cluster) -> None:
    address, workers = dask_cluster
    # 20 s runs (~50-100 ms each with the compiled kernels): 1 s runs let the 20-run campaign finish between
    # two polls of the table, before the kill (then 20 rows are there when killed: nothing to test)
    path = campaign_file(tmp_path, 8, duration_s=20.0)
    reference = tmp_path / "reference"
    cli.run_campaign(load_campaign(path), reference, InProcessEngine(), progress=False)
    wait_for_workers(address, 2)
    out = tmp_path / "cluster"
    run = subprocess.Popen(
        [str(BIN / "pam-campaign"), "run", str(path), "--out", str(out), "--scheduler", address, "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    table = out / "results.csv"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not table.exists() or len(table.read_text().splitlines()) < 4):
        time.sleep(0.05)
    rows_when_killed = len(table.read_text().splitlines()) - 1
    workers[0].kill()
    _, err = run.communicate(timeout=120)
    assert run.returncode == 0, err.decode()[-2000:]
    assert rows_when_killed < 2 * (8 + 2)  # killed mid-campaign
    assert table.read_text() == (reference / "results.csv").read_text()
