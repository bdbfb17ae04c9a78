"""The command line parses before it imports what only its commands need: `okbc --help` and a
refused argument never load scipy.stats, matplotlib, Dask or the runner."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("scipy.stats", "matplotlib", "distributed", "okbc.experiments.runner", "okbc.figures")
SCRIPT = """
import json, sys
from okbc import cli
try:
    cli.main({argv!r})
except SystemExit:
    pass
print(json.dumps(sorted(m for m in {heavy!r} if m in sys.modules)))
"""


def loaded_by(argv: list[str]) -> list[str]:
    code = SCRIPT.format(argv=argv, heavy=HEAVY)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    return json.loads(done.stdout.splitlines()[-1])


def test_help_and_refused_arguments_import_nothing_heavy():
    assert loaded_by(["--help"]) == []
    assert loaded_by(["run", "--task", "acrobot", "--set", "alpha=-1"]) == []


def test_a_command_imports_what_it_needs():
    # scipy.stats itself waits for the first statistic computed (okbc run computes none)
    assert {"matplotlib", "okbc.figures"} <= set(loaded_by(["plot", "/nonexistent-okbc-folder"]))
