"""The one exception the client raises for a refused or failed call."""

from __future__ import annotations

import json

import grpc

# The service's error classes (Zenoh error replies, HTTP bodies) -> gRPC codes.
_CLASS_TO_CODE = {
    "invalid_argument": grpc.StatusCode.INVALID_ARGUMENT,
    "not_found": grpc.StatusCode.NOT_FOUND,
    "resource_exhausted": grpc.StatusCode.RESOURCE_EXHAUSTED,
    "unavailable": grpc.StatusCode.UNAVAILABLE,
    "aborted": grpc.StatusCode.ABORTED,
    "internal": grpc.StatusCode.INTERNAL,
}


class UnrealnetError(Exception):
    """A call the service refused or that did not complete.

    ``code`` is a :class:`grpc.StatusCode` (``INVALID_ARGUMENT``,
    ``NOT_FOUND``, ``UNAVAILABLE``, ...) for every transport, Zenoh included;
    ``code_name`` is its name as a string. ``message`` is the service's
    message, which names the offending field (e.g. ``cloud.xyz_m``).
    """

    def __init__(self, code: grpc.StatusCode, message: str):
        super().__init__(f"{code.name}: {message}")
        self.code = code
        self.message = message

    @property
    def code_name(self) -> str:
        return self.code.name

    @classmethod
    def from_rpc(cls, e: grpc.RpcError) -> "UnrealnetError":
        code = e.code() if hasattr(e, "code") else grpc.StatusCode.UNKNOWN
        details = e.details() if hasattr(e, "details") else str(e)
        return cls(code or grpc.StatusCode.UNKNOWN, details or "")

    @classmethod
    def from_zenoh_reply(cls, payload: bytes) -> "UnrealnetError":
        """The service's Zenoh error reply: JSON ``{"code", "message"}``."""
        text = payload.decode("utf-8", errors="replace")
        try:
            body = json.loads(text)
            code = _CLASS_TO_CODE.get(str(body.get("code")), grpc.StatusCode.UNKNOWN)
            return cls(code, str(body.get("message", text)))
        except (ValueError, AttributeError):
            return cls(grpc.StatusCode.UNKNOWN, text)
