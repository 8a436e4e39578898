"""Command lines derived from config dataclasses (tyro), with argparse-style one-line errors.

>>> args = parse(TrainArgs, argv, prog="python -m icwm_mj.experts.train")

Every field of the dataclass is a flag (``rollout_steps`` -> ``--rollout-steps``, a bool
``progress`` -> ``--progress / --no-progress``), documented by the field's docstring or comment. A
bad command exits with status 2 and one line ``PROG: error: ...`` naming the flag, as argparse
does: tyro's own parse errors are folded to that line, and :func:`usage_error` reports the checks
a CLI makes after parsing.
"""

from __future__ import annotations

import contextlib
import io
import sys
from collections.abc import Sequence
from typing import Any, NoReturn, TypeVar

T = TypeVar("T")

_BOX = str.maketrans("", "", "╭╮╰╯│─┃━┏┓┗┛")


def usage_error(prog: str, message: str) -> NoReturn:
    """Print ``PROG: error: MESSAGE`` (one line) to stderr and exit with status 2."""
    print(f"{prog}: error: {' '.join(str(message).split())}", file=sys.stderr)
    raise SystemExit(2)


def _one_line(text: str) -> str:
    """tyro's boxed error as one line: the title, then the message up to the first rule."""
    lines = []
    for raw in text.splitlines():
        if raw.strip().startswith("│ ──") or "For full helptext" in raw:
            if len(lines) > 1:
                break
            continue
        line = " ".join(raw.translate(_BOX).split())
        if line:
            lines.append(line)
    if not lines:
        return "bad arguments"
    return f"{lines[0]}: {' '.join(lines[1:])}" if len(lines) > 1 else lines[0]


def parse(cls: type[T], argv: Sequence[str] | None, *, prog: str, description: str | None = None,
          default: T | None = None) -> T:
    """``tyro.cli(cls)`` over ``argv`` (None: ``sys.argv[1:]``); ``default`` supplies the defaults
    (a preset). ``--help`` prints and exits 0; a parse error exits 2 with one line."""
    import tyro

    kw: dict[str, Any] = {} if default is None else {"default": default}
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            return tyro.cli(cls, args=list(sys.argv[1:] if argv is None else argv), prog=prog,
                            description=description, **kw)
    except SystemExit as exc:
        if exc.code == 2:
            usage_error(prog, _one_line(err.getvalue()))
        sys.stderr.write(err.getvalue())
        raise
