"""research/campaign.sh and research/odt_chain.sh start a background job named by its pid file and log."""

import os
import subprocess
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("job", ["campaign", "campaign2"])
def test_campaign_start_writes_the_named_jobs_pid_file_and_log(tmp_path, job):
    env = dict(os.environ, CAMPAIGN_ROOT=str(tmp_path), CAMPAIGN_JOB=job, PYTHON="true")
    done = subprocess.run(
        ["bash", str(REPO / "research/campaign.sh"), "start", "--only", "04_tokenization"],
        env=env, capture_output=True, text=True, timeout=60,
    )
    assert done.returncode == 0, done.stderr
    assert f"started the campaign ({job}, pid " in done.stdout
    pid = int((tmp_path / f"{job}.pid").read_text())
    assert pid > 0 and (tmp_path / f"{job}.log").exists()
    for _ in range(100):  # the stand-in job (`true`) ends at once
        if subprocess.run(["kill", "-0", str(pid)], capture_output=True).returncode != 0:
            break
        time.sleep(0.05)


def test_stop_waits_for_the_job_to_end_so_that_start_right_after_starts_a_new_one(tmp_path):
    """A job takes a moment to end after SIGTERM (a campaign's run workers): `stop; start` in a
    script used to find it still running and start nothing."""
    slow = tmp_path / "slow-job"
    slow.write_text("#!/bin/bash\ntrap 'sleep 1; exit 0' TERM\nsleep 30 &\nwait\n")
    slow.chmod(0o755)
    env = dict(os.environ, CAMPAIGN_ROOT=str(tmp_path), PYTHON=str(slow))

    def campaign(command):
        return subprocess.run(["bash", str(REPO / "research/campaign.sh"), command], env=env,
                              capture_output=True, text=True, timeout=60)

    assert "started the campaign" in campaign("start").stdout
    first = int((tmp_path / "campaign.pid").read_text())
    time.sleep(0.5)  # the job has set its trap
    stopped = campaign("stop")
    assert stopped.returncode == 0 and f"stopped the campaign (pid {first})" in stopped.stdout
    assert subprocess.run(["kill", "-0", str(first)], capture_output=True).returncode != 0  # gone already
    again = campaign("start")
    assert "started the campaign" in again.stdout, again.stdout
    campaign("stop")


def test_share_runs_the_command_in_its_own_autogroup_at_niceness_19_and_passes_its_status():
    share = [str(REPO / "scripts/share.sh")]
    assert subprocess.run([*share, "bash", "-c", "exit 3"], timeout=60).returncode == 3
    done = subprocess.run([*share, "python", "-c", "import os; print(os.nice(0))"], capture_output=True,
                          text=True, timeout=60)
    assert done.stdout.strip() == "19"
    ours = _autogroup_of_this_process()
    if ours is None:
        pytest.skip("this kernel (or sandbox) shows no scheduler autogroup in /proc/self/autogroup")
    theirs = subprocess.run([*share, "cat", "/proc/self/autogroup"], capture_output=True, text=True,
                            timeout=60).stdout.split()
    assert theirs[0] != ours and theirs[-1] == "19"  # a group of its own, weighted as niceness 19


def _autogroup_of_this_process():
    """The '/autogroup-N' name of this process's group, or None where the kernel shows none: some
    sandboxes have the file but leave it empty."""
    try:
        fields = Path("/proc/self/autogroup").read_text().split()
    except OSError:
        return None
    return fields[0] if fields and fields[0].startswith("/autogroup-") else None
