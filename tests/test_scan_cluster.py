"""`--scans --cluster`: one scan per task on a Dask distributed cluster (here a local one of
two worker processes), with summary.json as the local `--jobs` run writes it, and a scan
whose worker is lost re-run on the other."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import REPO, realdata_path

distributed = pytest.importorskip("distributed")
psutil = pytest.importorskip("psutil")


@pytest.fixture(scope="module")
def cluster():
    """A scheduler and two worker processes of one thread each, restarted when lost."""
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as local:
        with distributed.Client(local.scheduler_address) as client:
            yield local.scheduler_address, client


def _batch(address: str, out, *scans, extra=()) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(REPO / "batch" / "run.py"), "--scans",
                             *map(str, scans), "--cluster", address, "--out", str(out), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)


def test_scans_run_on_the_cluster_and_a_bad_scan_is_reported(cluster, tmp_path):
    address, _ = cluster
    bad = tmp_path / "broken"
    bad.mkdir()
    (bad / "scan.json").write_text('{"format": "roomrecon-scan", "frames": [{}]}')
    json_file = realdata_path("roomplan", "libroom", "Room.json")
    usdz_file = realdata_path("roomplan", "libroom", "Room.usdz")
    process = _batch(address, tmp_path / "out", json_file, usdz_file, bad)
    stdout, stderr = process.communicate(timeout=300)
    assert process.returncode == 2, stderr
    assert "Room.json: done" in stdout and "broken: FAILED: error: " in stdout
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())["scans"]
    assert [s["exit_code"] for s in summary] == [0, 0, 2]
    assert summary[2]["error"].startswith("error: ") and "scan.json" in summary[2]["error"]
    assert [s["scan"] for s in summary] == [str(json_file), str(usdz_file), str(bad)]
    for name in ("Room.json", "Room.usdz"):
        report = json.loads((tmp_path / "out" / name / "report.json").read_text())
        assert report["scan"]["walls"] == 7


def test_a_scan_whose_worker_is_lost_is_run_again_on_another(cluster, tmp_path,
                                                              small_sample_scan):
    address, client = cluster
    process = _batch(address, tmp_path / "out", small_sample_scan,
                     extra=("--stop-after", "capture_plan"))
    deadline, running_on = time.monotonic() + 60, None
    while running_on is None and time.monotonic() < deadline:
        running_on = next((worker for worker, keys in client.processing().items() if keys),
                          None)
        time.sleep(0.2)
    assert running_on, "the scan never started on a worker"
    time.sleep(2)  # well into the scan
    pid = client.run(os.getpid, workers=[running_on])[running_on]
    os.kill(pid, signal.SIGKILL)  # the worker is lost; its nanny starts a new one
    stdout, stderr = process.communicate(timeout=300)
    assert process.returncode == 0, stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())["scans"]
    assert [(s["exit_code"], s["error"]) for s in summary] == [(0, "")]
    assert (tmp_path / "out" / small_sample_scan.name / "capture_plan.json").is_file()
    leftovers = [p.name for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]
    assert leftovers == [], "the lost worker's scan must not linger"
    still_running = [process.pid for process in psutil.process_iter(["cmdline"])
                     if str(tmp_path / "out") in " ".join(process.info["cmdline"] or [])]
    assert still_running == [], "the lost worker's scan process must end with its worker"


def test_an_unreachable_scheduler_exits_2_naming_it(tmp_path):
    address = "tcp://127.0.0.1:9"
    result = subprocess.run([sys.executable, str(REPO / "batch" / "run.py"), "--scans",
                             str(tmp_path), "--cluster", address, "--out",
                             str(tmp_path / "out")],
                            capture_output=True, text=True, cwd=REPO, timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1].startswith(
        f"error: --cluster {address}: cannot reach the scheduler")


def test_a_scan_process_ends_with_the_worker_that_started_it():
    """Linux's parent-death signal: a cluster worker killed outright takes its scan's process
    with it, so the scan's retry on another worker is the only one writing its OUT."""
    worker = subprocess.Popen([sys.executable, "-c",
                               "from scan_workers import run_command; "
                               "run_command(['sleep', '60'], ends_with_parent=True)"],
                              cwd=REPO / "batch")
    deadline, scan = time.monotonic() + 30, None
    while scan is None and time.monotonic() < deadline:
        scan = next(iter(psutil.Process(worker.pid).children()), None)
        time.sleep(0.1)
    assert scan is not None
    worker.kill()
    worker.wait()
    assert psutil.wait_procs([scan], timeout=10)[1] == [], "the scan outlived its worker"
