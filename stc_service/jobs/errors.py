"""Errors of the worker queue that the user can fix (bad input folders, bad options)."""

from __future__ import annotations


class JobInputError(ValueError):
    """An input the job cannot use; the message says which and what to do."""
