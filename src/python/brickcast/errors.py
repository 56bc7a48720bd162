"""brickcast's exceptions.

Every error brickcast raises is a :class:`Error`, and also the built-in
exception that fits it, so ``except ValueError`` catches a bad argument as it
would for any Python library. Each carries the one-line message the CLI would
print (naming the file, grid, field or argument). An error never ends the
interpreter: the process stays usable after it.
"""


class Error(Exception):
    """Any brickcast error."""


class InputError(Error, ValueError):
    """A bad argument, setting, transfer function, colormap or field name."""


class FileError(Error, OSError):
    """A missing, unreadable or damaged file."""


class RenderError(Error, RuntimeError):
    """A failure while rendering or communicating (MPI)."""


__all__ = ["Error", "InputError", "FileError", "RenderError"]
