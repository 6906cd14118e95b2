"""``.ci/run`` builds its environment in a temporary folder and never touches the user's
``.venv`` (issue 18). Read, not run: a run takes minutes (`.ci/run` itself)."""
import subprocess
from pathlib import Path

CI = Path(__file__).resolve().parents[2] / ".ci" / "run"


def test_ci_builds_a_temporary_environment_and_leaves_dot_venv_alone():
    script = CI.read_text()
    commands = [line.strip() for line in script.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    assert subprocess.run(["bash", "-n", str(CI)]).returncode == 0
    assert not [line for line in commands if ".venv" in line]               # it was: rm -rf .venv
    assert 'VENV="$(mktemp -d)/venv"' in commands
    assert any(line.startswith("trap ") and "rm -rf" in line and "EXIT" in line for line in commands)
    install, lint, types = (commands.index(c) for c in ('"$VENV/bin/pip" install -q \'.[test,dask,gym,fast]\'',
                                                        '"$VENV/bin/ruff" check .', '"$VENV/bin/mypy"'))
    assert install < lint < types and commands[-1] == '"$VENV/bin/pytest"'   # the README's test command last


def test_ci_runs_the_mujoco_free_tier_with_mujoco_blocked():
    text = CI.read_text()
    assert 'pytest" -m "not physics"' in text and 'PYTHONPATH="$BLOCKED"' in text
    assert "raise ImportError" in text
