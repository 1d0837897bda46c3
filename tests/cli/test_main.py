"""The CLI shell: commands found from ``cmd_*.py``, loaded only when used, typed errors."""

from __future__ import annotations

import json
import subprocess
import sys

from evslip.cli.main import main

ALL = ["control", "convert", "demo", "detect", "experiment", "features", "info", "run",
       "simulate"]


def test_help_lists_every_command(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    listed = [line.split()[0] for line in out.split("Commands:")[1].strip().splitlines()]
    assert listed == ALL


def test_unknown_command_is_a_usage_error(capsys):
    assert main(["nosuch"]) == 2
    assert "No such command 'nosuch'" in capsys.readouterr().err


def _modules_after(args: list[str]) -> set[str]:
    code = ("import sys, json\nfrom evslip.cli.main import main\n"
            f"code = main({args!r})\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.startswith(('evslip.cli', "
            "'rich', 'numba')))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    return set(json.loads(out.strip().splitlines()[-1]))


def test_a_command_imports_only_its_own_module():
    loaded = _modules_after(["info", "--help"])
    assert "evslip.cli.cmd_info" in loaded
    assert not any(m.startswith(("evslip.cli.cmd_control", "evslip.cli.cmd_features", "rich",
                                 "numba")) for m in loaded), loaded
    everything = {m for m in _modules_after(["--help"]) if m.startswith("evslip.cli.cmd_")}
    assert everything == {f"evslip.cli.cmd_{name}" for name in ALL}
