"""Bad input versus bugs: how an exception is told to the user.

The command line has one error boundary (:mod:`camoptics.cli`). It must say "your input is bad"
in one line for every file or value a user can get wrong, and still show a real bug as a bug.
Python's exception types do not say which is which (a ``TypeError`` can come from a camera file
whose ``image_width`` is ``null`` or from a slip in our own code), so the *place* decides:

- **Readers declare what they read.** Code that parses a file runs inside
  :func:`reading` (``with reading(path, "a camera file"):``). Whatever a file's content makes a
  parser raise there (``TypeError``, ``IndexError``, ``OverflowError``, ``RecursionError``,
  ``struct.error``, ``cv2.error``, ``UnicodeDecodeError``, ...) is the file's fault, and becomes
  an :class:`InputError` naming the file and what was expected; a ``MemoryError`` there says the
  file asks for more memory than there is.
- **Values are validated where they are parsed** (options, numbers in files) and degenerate data
  is refused by the function that meets it, with a ``ValueError`` that says what was expected.
- Everything else is a **bug**: an exception that is not a ``ValueError`` (of which
  :class:`InputError` is one), an ``OSError`` (a missing or unreadable file), an ``EOFError``
  (an empty file), or a ``MemoryError`` (too large an input), raised outside a reader.

:func:`is_input_error` applies that rule; the CLI prints input errors as
``camoptics: error: ...`` with exit status 2, and bugs with their traceback, a line saying that
this is a bug in camoptics, and exit status 70 (``EX_SOFTWARE`` of BSD's ``sysexits.h``).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import Any

__all__ = ["BUG_EXIT_STATUS", "InputError", "describe", "is_input_error", "one_line", "reading"]

#: Exit status of an internal error (``EX_SOFTWARE``); input errors exit with 2.
BUG_EXIT_STATUS = 70


class InputError(ValueError):
    """A file or value that is not what was expected (one line, naming it)."""


def one_line(exc: BaseException) -> str:
    """The first line of an exception's message (its type name when it has none)."""
    text = str(exc).strip()
    if isinstance(exc, KeyError) and exc.args:
        text = str(exc.args[0])
    return text.splitlines()[0] if text else type(exc).__name__


#: Exceptions that mean the input (a file, a value, the machine's memory) is at fault.
_INPUT_TYPES: tuple[type[BaseException], ...] = (ValueError, OSError, EOFError, MemoryError)


def is_input_error(exc: BaseException) -> bool:
    """True for the exceptions bad input causes (see the module docstring), False for bugs."""
    return isinstance(exc, _INPUT_TYPES)


def describe(exc: BaseException) -> str:
    """One line for a failed item of a batch: the message, with the type for non-input errors.

    A bug is labelled as one, so that a batch that names its failed items does not pass an
    internal error off as a bad file.
    """
    if isinstance(exc, MemoryError):
        return "not enough memory for this input (MemoryError)"
    if is_input_error(exc):
        return one_line(exc)
    return f"internal error {type(exc).__name__}: {one_line(exc)} (this is a bug in camoptics)"


def _name(source: Any) -> str:
    return os.fspath(source) if isinstance(source, os.PathLike) else str(source)


@contextlib.contextmanager
def reading(source: Any, expected: str) -> Iterator[None]:
    """Turn whatever parsing ``source`` raises into an :class:`InputError` naming it.

    Parameters
    ----------
    source : path-like or str
        The file (or option) being read, as the user named it.
    expected : str
        What it should be, for the message: ``"a camera file"``, ``"a raw file"``.

    Notes
    -----
    A missing file (``FileNotFoundError`` and the other ``OSError``) passes through unchanged: its
    message already names the file. A ``ValueError`` that names the file passes through too; one
    that does not gets the file's name in front.
    """
    name = _name(source)
    try:
        yield
    except InputError:
        raise
    except OSError:
        raise
    except MemoryError:
        raise InputError(
            f"{name}: expected {expected}, but reading it needs more memory than is free "
            "(a corrupt size field, or a larger limit than this machine holds)"
        ) from None
    except ValueError as exc:
        msg = one_line(exc)
        if name in msg or os.path.basename(name) in msg:
            raise  # it names the file already (a PixelLimitError keeps its type)
        raise InputError(f"{name}: {msg}") from exc
    except Exception as exc:
        raise InputError(f"{name}: expected {expected}, got {type(exc).__name__}: {one_line(exc)}") from exc
