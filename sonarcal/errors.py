"""One exception tree for everything a user can get wrong.

The CLI catches :class:`SonarcalError` only, prints ``error: <message>`` and exits 1. Foreign
exceptions (mcap, rosbags, numpy, OS) are translated where the layers meet, with ``from err``.
"""


class SonarcalError(Exception):
    """Base class: a failure the message explains to the user in one line."""


class InputError(SonarcalError):
    """An input file, option or value that cannot be used (missing, wrong kind, wrong version)."""


class ConfigError(InputError):
    """A configuration file with an unknown key, a wrongly typed or an out-of-range value."""


class LogError(InputError):
    """A log that cannot be read (not MCAP, no usable topic, damage under ``--strict``)."""


class OutputError(SonarcalError):
    """An output that cannot be written: exists without ``--force``, unwritable, disk full."""


def unreadable(path: object, err: OSError) -> str:
    """Why an input cannot be read, in one line: ``<path> cannot be read: Permission denied``."""
    return f"{path} cannot be read: {err.strerror or err}"


class OutOfMemoryError(SonarcalError):
    """The machine ran out of memory (decompressing a log's chunk, say): not damage in the input."""
