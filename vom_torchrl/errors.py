"""The one exception type the library raises for bad input.

The CLI prints its message on one line and exits non-zero, so every check that guards user input
raises this with a message that names the problem and the value that caused it.
"""

from __future__ import annotations


class VomError(ValueError):
    """Bad input to vom-torchrl: an unknown name, a file that does not fit, a shape mismatch."""


def first_line(err: BaseException, skip: str | None = None) -> str:
    """The first non-empty line of an error's message (leaving out lines that hold ``skip``), or
    its type's name if none is left (an ``EOFError`` says nothing): what a one-line message quotes
    of an error from below."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip() and not (skip and skip in line)]
    return lines[0] if lines else type(err).__name__


#: the longest error line the CLI prints: whatever an input quotes, the line stays readable
MESSAGE_LIMIT = 300


def bounded(message: str, limit: int = MESSAGE_LIMIT) -> str:
    """``message`` on one line of at most about ``limit`` characters: a message quoting a huge input
    (a 50 MB pool string, a whole file) keeps its start, which names the problem, and its end."""
    line = " ".join(message.split())
    if len(line) <= limit:
        return line
    head, tail = line[: limit - 80], line[-40:]
    return f"{head} … ({len(line) - len(head) - len(tail):,} characters cut) … {tail}"
