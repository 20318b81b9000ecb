"""MCAP files: the seeking, salvaging reader and the batch writer, on the mcap library's records.

``records`` parses each record with ``mcap.records``; ``layout`` finds the blocks (from the summary,
or by a scan after damage); ``channels`` reads an intact file's topic names alone; ``chunks``
decompresses and checks a chunk and locates its messages as arrays; ``source`` serves a file's
windows; ``batchwriter`` writes message batches with numpy;
``writer`` is the ROS 2 log writer the simulator and ``convert`` use. docs/architecture.md has the
measurement behind each hand-written piece.
"""

from .source import McapSource
from .writer import LogWriter

__all__ = ["LogWriter", "McapSource"]
