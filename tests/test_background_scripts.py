"""scripts/campaign.sh and scripts/odt_chain.sh start a background job named by its pid file and log."""

import os
import subprocess
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("job", ["campaign", "campaign2"])
def test_campaign_start_writes_the_named_jobs_pid_file_and_log(tmp_path, job):
    env = dict(os.environ, CAMPAIGN_ROOT=str(tmp_path), CAMPAIGN_JOB=job, PYTHON="true")
    done = subprocess.run(
        ["bash", str(REPO / "scripts/campaign.sh"), "start", "--only", "04_tokenization"],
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
