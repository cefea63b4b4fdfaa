"""The wire contract of the Zenoh runtime: keys, codec, messages, error codes and limits.

Every process (worker, aggregator, client, deployment) builds its key expressions and its
messages here and nowhere else; ``docs/PROTOCOL.md`` is the same contract in prose for
clients in other languages. Nothing here imports Zenoh: the contract is pure and is
tested without a session (the session helpers live in :mod:`enslsr.runtime`).
"""

from enslsr.errors import ALL_CODES, Code, RemoteError, TransportError, WireError
from enslsr.wire.codec import check_image, decode_map, encode_map, pack_array, unpack_array
from enslsr.wire.keys import (
    PLAN_KEY_ANY,
    aggregator_token_key,
    check_name,
    ensemble_of,
    key_chunk,
    member_info_key,
    member_of_reply,
    member_of_token,
    member_plan_fanout,
    member_plan_key,
    member_token_key,
    member_token_pattern,
    plan_key,
    result_key,
    status_key,
)
from enslsr.wire.limits import (
    DEFAULT_DEADLINE_MS,
    DEFAULT_MAX_PLANS,
    DTYPES,
    MAX_DEADLINE_MS,
    MAX_IMAGE_SIDE,
    MAX_NDIM,
    MAX_PLANS,
    MAX_QUERY_ID,
    MAX_REPLY_BYTES,
    MAX_REQUEST_BYTES,
    PROTOCOL_VERSION,
)
from enslsr.wire.messages import (
    MemberInfo,
    MemberReply,
    PlanReply,
    PlanRequest,
    Status,
    decode_error,
    error_reply,
    plan_from_map,
    plan_to_map,
)

__all__ = [
    "ALL_CODES",
    "Code",
    "DEFAULT_DEADLINE_MS",
    "DEFAULT_MAX_PLANS",
    "DTYPES",
    "MAX_DEADLINE_MS",
    "MAX_IMAGE_SIDE",
    "MAX_NDIM",
    "MAX_PLANS",
    "MAX_QUERY_ID",
    "MAX_REPLY_BYTES",
    "MAX_REQUEST_BYTES",
    "MemberInfo",
    "MemberReply",
    "PLAN_KEY_ANY",
    "PROTOCOL_VERSION",
    "PlanReply",
    "PlanRequest",
    "RemoteError",
    "Status",
    "TransportError",
    "WireError",
    "aggregator_token_key",
    "check_image",
    "check_name",
    "decode_error",
    "decode_map",
    "encode_map",
    "ensemble_of",
    "error_reply",
    "key_chunk",
    "member_info_key",
    "member_of_reply",
    "member_of_token",
    "member_plan_fanout",
    "member_plan_key",
    "member_token_key",
    "member_token_pattern",
    "pack_array",
    "plan_from_map",
    "plan_key",
    "plan_to_map",
    "result_key",
    "status_key",
    "unpack_array",
]
