"""CDR, vectorised: chosen fields of a whole batch of messages decoded with numpy (``decode``,
``walk``), batches of fixed-layout messages encoded (``encode``, ``layout``), and the typestores
of a log's own schemas (``schemas``), all following rosbags' rules."""

from .decode import decode_fields, leaf_fields
from .encode import BatchEncoder
from .schemas import typestore_from_schema

__all__ = ["BatchEncoder", "decode_fields", "leaf_fields", "typestore_from_schema"]
