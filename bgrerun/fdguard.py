"""Keep file descriptor 1 clean while numbers are crunched.

The importer's stdout is an RRD stream and ``analyze --json -`` writes JSON there; a
library that prints (LAPACK's ``xerbla`` messages, a stray ``print``) must not corrupt it.
``sys.stdout`` redirection does not reach C and Fortran code, so :func:`stdout_to_stderr`
points descriptor 1 itself at descriptor 2 for the duration, then puts it back.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def stdout_to_stderr() -> Iterator[None]:
    """Within the block, anything written to descriptor 1 (or ``sys.stdout``) goes to
    stderr. Nested use is harmless; without a usable descriptor 1 or 2 it does nothing."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):
        yield
        return
    try:
        try:
            os.dup2(2, 1)
        except OSError:
            yield
            return
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        with contextlib.suppress(OSError, ValueError):
            sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
