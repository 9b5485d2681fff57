"""scripts/gpu_check.sh, planned on the CPU (--dry-run): every step it would run on a GPU machine, within the
8-minute budget, naming files that exist, and the JSON it writes."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "gpu_check.sh"
STEPS = ["env", "deps", "data", "smoke_bf16", "ddp", "zero2", "resume_first", "resume", "data_pipeline", "realtime"]


def dry_run(tmp_path: Path, gpus: int) -> tuple[str, dict]:
    out = tmp_path / f"gpu_check_{gpus}.json"
    cmd = ["bash", str(SCRIPT), "--dry-run", "--out", str(out), "--python", sys.executable, "--work", str(tmp_path)]
    env = {"PATH": "/usr/bin:/bin", "GPU_CHECK_GPUS": str(gpus)}
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout, json.loads(out.read_text())


def test_the_script_is_valid_bash() -> None:
    assert subprocess.run(["bash", "-n", str(SCRIPT)]).returncode == 0


@pytest.mark.parametrize("gpus", [1, 8])
def test_the_dry_run_plans_every_step_within_eight_minutes(tmp_path, gpus: int) -> None:
    stdout, result = dry_run(tmp_path, gpus)
    assert result["dry_run"] is True and list(result["steps"]) == STEPS
    limits = [int(s) for s in re.findall(r"^would run \[\w+, <= (\d+)s\]", stdout, re.M)]
    assert sum(limits) < 8 * 60
    steps = result["steps"]
    if gpus == 1:
        assert steps["ddp"]["status"].startswith("skipped")
    else:
        assert steps["ddp"]["status"] == "planned" and f"--num_processes {gpus}" in steps["ddp"]["command"]
    assert "--config_file configs/accelerate/deepspeed_zero2.yaml" in steps["zero2"]["command"]
    assert "train.precision.mixed_precision=bf16" in steps["smoke_bf16"]["command"]
    assert "train.output.resume=auto" in steps["resume"]["command"]
    assert "train.epochs=1" in steps["resume_first"]["command"]
    assert "--device cuda" in steps["data_pipeline"]["command"]
    for name, step in steps.items():  # every repository file a step names exists
        for word in (step["command"] or "").split():
            if re.fullmatch(r"[\w/]+\.(py|yaml|json)", word):
                assert (ROOT / word).is_file(), f"{name}: {word}"
