"""The ``tddob`` command line.

Each subcommand lives in its own module of this package and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a callable taking
the parsed arguments and returning an exit code. Modules are discovered, so adding a
subcommand is adding a file.

Errors from the project's tree are printed as one line, without a traceback, and the
command exits with status 2 (the warnings raised before a refusal are not shown: the
refusal says what is wrong; a command that ends well shows its warnings at the end, one
line each); so are the operating system's (a folder that cannot be
written, a full disk: ``OSError``) and running out of memory (a run too long for RAM).
A closed stdout (``tddob ... | head``) ends the command quietly.
"""

from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import re
import sys
import warnings
from collections.abc import Sequence
from typing import Any, NoReturn

from tddob import __version__
from tddob.errors import TddobError

__all__ = ["main", "build_parser", "emit_json", "HelpFormatter", "add_robot_arguments",
           "robot_from_args", "locks_from_args", "loader_flags"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # argparse's usage errors: also one line, exit 2
        text = " ".join(message.split())
        if len(text) > 300:  # "invalid int value: '999…'" of a 5000-digit number
            text = text[:297] + "..."
        self.exit(2, f"tddob: error: {text}\n")


def check_widths(args: argparse.Namespace) -> None:
    """Every integer option below 2**64 in magnitude (a 400-digit --samples would overflow
    whatever C or numpy code it reaches), refused by its flag in one line."""
    from tddob._input import MAX_INT_BITS, short

    for dest, value in vars(args).items():
        for v in value if isinstance(value, list) else [value]:
            if isinstance(v, int) and not isinstance(v, bool) and v.bit_length() > MAX_INT_BITS:
                raise TddobError(f"--{dest.replace('_', '-')}: expected an integer below "
                                 f"2**{MAX_INT_BITS}, got {short(v)}")


class HelpFormatter(argparse.HelpFormatter):
    """Appends "(default: X)" to a flag's help where it says something: not for a
    required argument, a flag without a default (None / False) or a help that already
    names its default."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if ("default" in text or action.required or d is None or d is False or d == []
                or d is argparse.SUPPRESS or not action.option_strings):
            return text
        shown = " ".join(str(x) for x in d) if isinstance(d, list) else str(d)
        return f"{text} (default: {shown})"


def add_robot_arguments(p: argparse.ArgumentParser, *, positional: bool = True,
                        name: str = "robot") -> None:
    """The robot of a command: NAME|PATH (or ``--robot``), ``--package-dir``, ``--lock``."""
    helptext = "a catalog name (tddob robots) or a URDF file path"
    if positional:
        p.add_argument(name, help=helptext)
    p.add_argument("--package-dir", action="append", default=None, metavar="DIR",
                   help="a folder that package:// mesh paths resolve against (repeatable)")
    p.add_argument("--lock", action="append", default=None, metavar="JOINT[=POS]",
                   help="lock a joint at its neutral value, or at POS (rad or m) (repeatable; "
                        "added to a catalog arm's own locks)")
    p.add_argument("--tip", default=None, metavar="LINK",
                   help="the arm ends at this link: lock every joint off the chain from the "
                        "root to it (at neutral, or where --lock J=POS says)")


#: the loader's parameter names -> the CLI flags that set them (in messages)
_LOADER_FLAGS = ((re.compile(r"\blocked_joints\b"), "--lock"),
                 (re.compile(r"\bpackage_dirs\b"), "--package-dir"),
                 (re.compile(r"^tip:"), "--tip:"))


def loader_flags(e: TddobError) -> TddobError:
    """The same error with the loader's parameter names spelled as the CLI's flags
    (``--lock``, not ``locked_joints``)."""
    text = str(e)
    for pattern, flag in _LOADER_FLAGS:
        text = pattern.sub(flag, text)
    if text == str(e):
        return e
    try:
        return type(e)(text)
    except TypeError:  # pragma: no cover - every class of the tree takes one message
        return e


def robot_from_args(args: argparse.Namespace, spec: str | None = None) -> Any:
    """:func:`tddob.model.load.load_robot` of ``spec`` (default ``args.robot``) with the
    command's ``--package-dir``, ``--lock`` and ``--tip`` (errors name those flags)."""
    from tddob.model.load import load_robot

    try:
        return load_robot(args.robot if spec is None else spec,
                          package_dirs=getattr(args, "package_dir", None),
                          locked_joints=getattr(args, "lock", None),
                          tip=getattr(args, "tip", None))
    except TddobError as e:
        raise loader_flags(e) from e


def locks_from_args(args: argparse.Namespace) -> list[str]:
    """``--lock`` with the joints ``--tip`` locks spelled out (what a Scenario records)."""
    if getattr(args, "tip", None) is None:
        return list(getattr(args, "lock", None) or [])
    from tddob.model.load import robot_source

    return list(robot_source(robot_from_args(args))["locked_joints"])


class _Version(argparse.Action):
    """``--version``: tddob's version and the compiled kernel's status (loaded only here)."""

    def __call__(self, parser: argparse.ArgumentParser, *_: Any) -> None:
        from tddob._kernel import status

        print(f"tddob {__version__}; {status()}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="tddob",
        description="Time-delayed disturbance observers (TD DOB, STD DOB) for joint-space "
        "position control of any fixed-base arm from a URDF. `tddob reproduce` is the paper's "
        "Section V; every command takes --json.")
    parser.add_argument("--version", action=_Version, nargs=0,
                        help="the version and whether the compiled kernel runs")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def emit_json(obj: Any) -> None:
    """Print ``obj`` as JSON on stdout (:func:`tddob.io.json_ready`: NaN / inf become null)."""
    from tddob.io import json_ready

    print(json.dumps(json_ready(obj), indent=2))


def _one_line_warning(message: Warning | str, category: type[Warning], filename: str,
                      lineno: int, line: str | None = None) -> str:
    return f"tddob: warning: {_one_line(Exception(str(message)))}\n"


def main(argv: Sequence[str] | None = None) -> int:
    saved = warnings.formatwarning
    warnings.formatwarning = _one_line_warning  # the CLI's warnings are one line too
    try:
        return _main(argv)
    finally:
        warnings.formatwarning = saved


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            check_widths(args)
            code = int(args.func(args) or 0)
        for w in caught:  # a command that ends well shows its warnings (one line each)
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
        return code
    except TddobError as e:  # a refusal is its one line: the warnings before it are not shown
        print(f"tddob: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away (| head): stop quietly
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # no second error when Python flushes stdout
        return 141
    except OSError as e:
        where = f": {e.filename}" if getattr(e, "filename", None) else ""
        print(f"tddob: error: {e.strerror or _one_line(e)}{where}", file=sys.stderr)
        return 2
    except MemoryError as e:
        print(f"tddob: error: out of memory ({_one_line(e) or 'MemoryError'}); shorten the "
              "run or log less often (--log-every)", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tddob: interrupted", file=sys.stderr)
        return 130


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
