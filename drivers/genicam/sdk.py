"""Importing the SWIG-built GenICam SDK bindings (pypylon, genicam, harvesters) safely.

Their extension modules emit ``DeprecationWarning: builtin type SwigPyPacked has no
__module__ attribute`` while they initialise.  Under ``-W error`` (the test suite's
setting) that warning becomes an exception inside the extension's init function, and
CPython crashes with a segmentation fault instead of raising.  Every import of these
packages goes through :func:`swig_import_guard`.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator


@contextlib.contextmanager
def swig_import_guard() -> Iterator[None]:
    with warnings.catch_warnings():
        warnings.filterwarnings(
            "ignore",
            message=r"builtin type (SwigPy\w+|swigvarlink) has no __module__",
            category=DeprecationWarning,
        )
        yield
