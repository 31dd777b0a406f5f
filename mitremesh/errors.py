"""Error types shared by all layers (layer 0).

Every error caused by a user's input derives from :class:`InputError`; its message names the
file, the field and what was expected. The CLI prints such errors as one line, exit code 2.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad user input: the message names the file/field and what was expected."""


class FormatError(InputError):
    """A file could not be parsed or holds fields of the wrong shape/type/range."""


class WriteError(OSError):
    """An output file could not be written (disk full, read-only, no permission).

    ``filename`` is the file being written and ``strerror`` the reason in words; the CLI
    prints it as one line, exit code 2. Not an :class:`InputError`: the inputs were fine.
    """
