"""Evaluation subprocesses end with the process that started them."""

import json
import os
import signal
import subprocess
import sys
import textwrap

import pytest

from _run_records import run_config
from _processes import assert_child_ends_with_its_killed_parent

import gap_rl.experiment as experiment

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's")

CHILD = "import sys, time; from gap_rl.parent_death import end_with_parent; end_with_parent(int(sys.argv[1])); " \
        "print('armed', flush=True); time.sleep(600)"


@linux_only
def test_a_child_started_from_a_waiting_thread_ends_when_its_parent_is_killed(tmp_path):
    # the parent starts the child as SnapshotEvaluations does: subprocess.run in a thread that waits for it
    pid_file = tmp_path / "child.pid"
    parent = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import os, subprocess, sys, threading, time
        def start():
            child = subprocess.Popen([sys.executable, "-c", {CHILD!r}, str(os.getpid())], stdout=subprocess.PIPE)
            assert child.stdout.readline().strip() == b"armed"
            open({str(pid_file)!r} + ".tmp", "w").write(str(child.pid))
            os.replace({str(pid_file)!r} + ".tmp", {str(pid_file)!r})
            child.wait()
        threading.Thread(target=start).start()
        time.sleep(600)
    """)])
    assert_child_ends_with_its_killed_parent(parent, pid_file)


@linux_only
def test_an_evaluation_whose_parent_has_already_gone_ends_before_it_starts(tmp_path):
    # pid 1 is never this test's pid, so to the evaluation its parent has died: it ends at
    # once, before it looks for the (missing) policy; without the flag it reports the policy
    cmd = [sys.executable, "-m", "gap_rl.evaluate", "--policy", str(tmp_path / "missing"), "--task", "can"]
    gone = subprocess.run(cmd + ["--parent-pid", "1"], capture_output=True, text=True, timeout=120)
    assert gone.returncode == -signal.SIGTERM, gone.stderr[-2000:]
    assert "missing" not in gone.stderr
    alone = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert alone.returncode not in (0, -signal.SIGTERM)
    assert "missing" in alone.stderr


def test_the_run_passes_its_own_pid_to_the_evaluation(tmp_path, monkeypatch):
    seen = {}

    def fake_run(cmd, **kwargs):
        seen["cmd"] = cmd
        out = cmd[cmd.index("--out") + 1]
        with open(out, "w") as f:
            json.dump({"success_rate": 0.5}, f)
        return subprocess.CompletedProcess(cmd, 0, "", "")

    monkeypatch.setattr(experiment.subprocess, "run", fake_run)
    cfg = experiment.with_defaults(run_config("gap"))
    result = experiment.evaluate_once(cfg, tmp_path / "policy", tmp_path / "eval.json", device="cpu",
                                      episodes=2, seed=7)
    cmd = seen["cmd"]
    assert cmd[cmd.index("--parent-pid") + 1] == str(os.getpid())
    assert result["success_rate"] == 0.5
