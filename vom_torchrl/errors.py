"""The one exception type the library raises for bad input.

The CLI prints its message on one line and exits non-zero, so every check that guards user input
raises this with a message that names the problem and the value that caused it.
"""

from __future__ import annotations


class VomError(ValueError):
    """Bad input to vom-torchrl: an unknown name, a file that does not fit, a shape mismatch."""
