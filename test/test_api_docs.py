"""docs/api.md's examples run as written: its Python blocks, in order, in one fresh interpreter."""
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit
DOC = Path(__file__).resolve().parents[1] / "docs" / "api.md"


def blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def test_the_api_page_has_examples_for_each_step():
    code = "\n".join(blocks())
    assert len(blocks()) >= 5
    for call in ("Scenario(", "run(", "batch=", "record=True", "timeseries.write(", "run_scenario("):
        assert call in code, call


def test_every_example_of_the_api_page_runs(tmp_path):
    # One script: later examples use what earlier ones built, as a reader's session would.
    script = tmp_path / "api_examples.py"
    script.write_text("\n\n".join(blocks()))
    env = {**os.environ, "PYTHONPATH": str(DOC.parents[1])}       # this checkout's code, as the suite tests it
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=280, cwd=tmp_path,
                         env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "mean roll error" in out.stdout and "rows:" in out.stdout
    assert (tmp_path / "flight.csv").is_file()
