"""The CLI's error output: every bad input is one line `error: <file or option>: <problem>` on stderr, exit 2.

`OneLineErrors` turns click's usage errors (a bad option value, a missing argument) into that one line; `fail`
prints a NestcraftError so (console markup in file names shown verbatim, newlines folded, long texts cut); the
`check_*` helpers refuse bad option values before any heavy import or any step runs.
"""

from __future__ import annotations

import sys

import typer
from rich.console import Console
from rich.markup import escape
from typer._click import exceptions as click_errors  # typer parses with its own copy of click
from typer.core import TyperGroup

from nestcraft.errors import NestcraftError

err_console = Console(stderr=True, width=None if sys.stderr.isatty() else 200)


class OneLineErrors(TyperGroup):
    """The command group with click's usage errors (a bad option value, a missing argument) as one line
    `error: <command>: <problem>` and exit code 2, instead of a usage box."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except click_errors.NoArgsIsHelpError as exc:  # the help was printed
            sys.exit(exc.exit_code)
        except click_errors.ClickException as exc:
            ctx = getattr(exc, "ctx", None)
            where = f"{ctx.command_path}: " if ctx is not None else ""
            got = _given(exc, sys.argv[1:] if args is None else list(args))
            err_console.print(f"[bold red]error:[/] {escape(one_line(where + exc.format_message() + got))} "
                              f"(see --help)", highlight=False, soft_wrap=True)
            sys.exit(2)
        except typer.Abort:
            err_console.print("aborted", highlight=False)
            sys.exit(1)
        sys.exit(code if isinstance(code, int) else 0)


def _given(exc: Exception, args: list[str]) -> str:
    """` (got 'abc')`: the value the user gave a badly-typed option (typer's message leaves it out)."""
    opts = getattr(getattr(exc, "param", None), "opts", None) or []
    for i, arg in enumerate(args):
        for opt in opts:
            if arg == opt and i + 1 < len(args):
                return f" (got {args[i + 1]!r})"
            if opt.startswith("--") and arg.startswith(opt + "="):
                return f" (got {arg[len(opt) + 1:]!r})"
    return ""


def one_line(text: str, limit: int = 6000) -> str:
    """One console line: newlines folded to spaces, at most `limit` characters (a 100 KB title stays quick);
    a longer text keeps its start (the file and the problem) and its end (what to try), cut in the middle."""
    text = " ".join(str(text).splitlines())
    if len(text) <= limit:
        return text
    half = (limit - 40) // 2
    return f"{text[:half]} ... ({len(text) - 2 * half:,} characters left out) ... {text[-half:]}"


def print_error(exc: NestcraftError, label: str = "error:") -> None:
    """`error: <file>: <problem>` on stderr, the file name and problem shown verbatim (no console markup)."""
    err_console.print(f"[bold red]{label}[/] {escape(one_line(exc))}", highlight=False, soft_wrap=True)


def fail(exc: NestcraftError) -> None:
    print_error(exc)
    raise typer.Exit(code=2)


def check_size(option: str, value: float | None, where: str | None = None) -> None:
    """A length option must be a finite number > 0 (NaN, inf, 0 and negatives exit 2 with one line)."""
    import math

    if value is not None and not (math.isfinite(value) and value > 0):
        fail(NestcraftError(f"{option} must be a finite number of mm > 0, got {value:g}", where))


def check_faces(faces: int | None, where: str) -> None:
    """A face budget between 4 and MAX_FACES (a larger one cannot be unfolded or cut by hand)."""
    if faces is None:  # before the import: the catalog schema (pydantic, yaml) costs a command without --faces
        return
    from nestcraft.catalog import MAX_FACES

    if faces < 4:
        fail(NestcraftError(f"face budget {faces} is below 4, the smallest closed triangle mesh", where))
    if faces > MAX_FACES:
        fail(NestcraftError(f"face budget {faces} is above {MAX_FACES:,}, the most a papermesh may have (its net "
                             "is cut by hand; the unfolder's overlap test grows with the square of the faces)",
                             where))


def check_paper(paper: str | None) -> None:
    """`--paper`: A4, A3, Letter, Legal, Tabloid or WxH in mm."""
    if paper is None:
        return
    from nestcraft.tasks.print.paper import parse_paper

    try:
        parse_paper(paper)
    except ValueError as exc:
        fail(NestcraftError(f"--paper: {exc}"))
