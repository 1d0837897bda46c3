"""Entry point of the ``evslip`` command.

Subcommands live in ``evslip/cli/cmd_*.py`` modules; each exposes ``COMMANDS``, a list of
click commands, and is found here in sorted order, so adding a command touches no shared file.
Any :class:`evslip.errors.EvslipError` (bad user input) becomes ``error: ...`` on stderr and
exit code 2, never a traceback; so does an operating-system error (a full disk, a permission).
Ctrl-C stops any command with ``aborted`` on stderr and exit code 130 (``evslip run`` prints
its summary first); what it was writing is not left behind (see :mod:`evslip.io.atomic`).
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import pkgutil
import sys

import click

import evslip
from evslip.errors import EvslipError

EXIT_USER_ERROR = 2
#: Exit code after Ctrl-C (128 + SIGINT, as a shell reports it).
EXIT_INTERRUPTED = 130


class GuardedGroup(click.Group):
    """A click group that reports evslip's typed errors (and missing files) without a traceback.

    Subcommand modules are imported on demand: ``evslip NAME`` first imports only
    ``cmd_NAME`` and falls back to all of them (``--help`` lists all), so one command does not
    pay for the imports of the others (numba, rich, ...).
    """

    _loaded = False

    def _load_all(self) -> None:
        if not self._loaded:
            self._loaded = True
            _register_commands(self)

    def list_commands(self, ctx: click.Context) -> list[str]:
        self._load_all()
        return super().list_commands(ctx)

    def get_command(self, ctx: click.Context, name: str):
        command = super().get_command(ctx, name)
        if command is None and not self._loaded and name.isidentifier() \
                and importlib.util.find_spec(f"evslip.cli.cmd_{name}") is not None:
            for candidate in importlib.import_module(f"evslip.cli.cmd_{name}").COMMANDS:
                self.add_command(candidate)
            command = super().get_command(ctx, name)
        if command is None:
            self._load_all()
            command = super().get_command(ctx, name)
        return command

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except EvslipError as exc:
            click.echo(f"error: {exc}", err=True)
            ctx.exit(EXIT_USER_ERROR)
        except OSError as exc:  # a missing file, a permission, a full disk: one line too
            reason = os.strerror(exc.errno) if exc.errno else (exc.strerror or str(exc))
            name = f": {exc.filename}" if exc.filename is not None else ""
            click.echo(f"error: {reason.splitlines()[0] if reason else exc!r}{name}", err=True)
            ctx.exit(EXIT_USER_ERROR)


@click.group(cls=GuardedGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(evslip.__version__, prog_name="evslip")
def cli() -> None:
    """evslip: feel slip through an event camera and tighten the grip before the object falls."""


def _register_commands(group: click.Group) -> None:
    import evslip.cli as package

    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        if info.name.startswith("cmd_"):
            module = importlib.import_module(f"evslip.cli.{info.name}")
            for command in module.COMMANDS:
                if command.name not in group.commands:
                    group.add_command(command)


def _caused_by_ctrl_c(exc: BaseException) -> bool:
    """Whether ``exc`` was raised because of a KeyboardInterrupt (its cause or context chain)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit code (used by the console script and by tests).

    A bad option or argument (click's usage errors) is one ``error: ...`` line with the
    command's ``--help`` hint, exit code 2, like evslip's own errors."""
    try:
        # (not standalone: click then returns ctx.exit's code instead of raising SystemExit)
        code = cli.main(args=argv, prog_name="evslip", standalone_mode=False)
    except click.exceptions.UsageError as exc:
        hint = ""
        if exc.ctx is not None:
            hint = f" (see '{exc.ctx.command_path} --help')"
        click.echo(f"error: {exc.format_message()}{hint}", err=True)
        return EXIT_USER_ERROR
    except click.exceptions.ClickException as exc:  # e.g. a file a click.File could not open
        click.echo(f"error: {exc.format_message()}", err=True)
        return exc.exit_code
    except click.exceptions.Abort:  # Ctrl-C (click turns KeyboardInterrupt into Abort)
        click.echo("aborted", err=True)
        return EXIT_INTERRUPTED
    except KeyboardInterrupt:  # a Ctrl-C outside click's own handling (parsing, cleanup)
        click.echo("\naborted", err=True)
        return EXIT_INTERRUPTED
    except RuntimeError as exc:
        # A Ctrl-C while a module is being imported can surface wrapped: Python turns an
        # exception raised in a class body's __set_name__ into "RuntimeError: Error calling
        # __set_name__ ..." chained to the KeyboardInterrupt (seen with ipaddress, 3.11)
        if not _caused_by_ctrl_c(exc):
            raise
        click.echo("\naborted", err=True)
        return EXIT_INTERRUPTED
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except SystemExit as exc:
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    return code if isinstance(code, int) else 0


if __name__ == "__main__":
    sys.exit(main())
