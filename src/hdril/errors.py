"""Errors the CLI reports as one line (no traceback): bad input, not bugs."""


class HdrilError(Exception):
    """A problem with the user's input, files or configuration."""


class DatasetError(HdrilError):
    """A dataset file is missing, foreign, of another format version, or inconsistent."""


class WriteFailed(DatasetError):
    """A dataset could not be written completely (e.g. a full disk); what was committed stays.

    HDF5 may still hold the failed buffers and retry them at interpreter exit, so the CLI ends
    the process right after reporting this.
    """
