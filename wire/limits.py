"""The protocol version and every limit of the wire contract (docs/PROTOCOL.md, Limits)."""

from __future__ import annotations

PROTOCOL_VERSION = 2
MAX_IMAGE_SIDE = 256  # pixels, each side of a start or goal image
MAX_REQUEST_BYTES = 4 * 1024 * 1024  # a plan request (two images plus options)
MAX_REPLY_BYTES = 64 * 1024 * 1024  # a member's or the aggregator's reply
MAX_PLANS = 100  # candidate plans per member and query
DEFAULT_MAX_PLANS = 20
DEFAULT_DEADLINE_MS = 2000
MAX_DEADLINE_MS = 60_000
MAX_NDIM = 8  # dimensions of an array
MAX_QUERY_ID = 128  # characters of a query id
MAX_MIN_MEMBERS = 10_000
MAX_AVOID = 16  # actions a request may ask no plan to begin with
MAX_ACTION_WIDTH = 64  # values of one action
DTYPES = ("uint8", "int32", "int64", "float32", "float64")
