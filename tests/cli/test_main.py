"""The CLI shell: commands found from ``cmd_*.py``, loaded only when used, typed errors."""

from __future__ import annotations

import json
import subprocess
import sys

from evslip.cli.main import main

ALL = ["control", "convert", "demo", "detect", "experiment", "features", "info", "run",
       "simulate", "view"]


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


def test_a_ctrl_c_wrapped_by_an_import_is_aborted_not_a_traceback(capsys, monkeypatch):
    """A Ctrl-C while a module is imported can arrive as "RuntimeError: Error calling
    __set_name__ ..." chained to the KeyboardInterrupt (ipaddress, Python 3.11): 'aborted'."""
    import click

    import evslip.cli.main as cli_main

    def wrapped(*args, **kwargs):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise RuntimeError("Error calling __set_name__ on 'cached_property'") from exc

    monkeypatch.setattr(click.Group, "main", wrapped)
    assert cli_main.main(["info", "x"]) == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == "aborted"

    def other(*args, **kwargs):
        raise RuntimeError("a real bug")

    monkeypatch.setattr(click.Group, "main", other)
    import pytest

    with pytest.raises(RuntimeError, match="a real bug"):
        cli_main.main(["info", "x"])
