"""Errors the CLI reports as one line (no traceback): bad input, not bugs."""


class HdrilError(Exception):
    """A problem with the user's input, files or configuration."""


class DatasetError(HdrilError):
    """A dataset file is missing, foreign, of another format version, or inconsistent."""
