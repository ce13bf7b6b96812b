"""What an agent receives, decoded and checked as the Rust processes decode
it (``Message::decode_as`` in crates/protocol/src/lib.rs, serde's derived
decoders with ``deny_unknown_fields``): a payload is either a whole, valid
message of this protocol version or a refusal with the cause the Rust agent
counts it under (crates/hmc/src/node/net.rs, ``cause_of``):

- ``oversized <Type>``: longer than ``MAX_RUN_MESSAGE_BYTES`` (64 KiB), refused
  by its length before anything else is read;
- ``malformed <Type>``: an encoding that names another format, message or
  version; bytes that are not UTF-8 or not JSON; JSON's ``NaN`` and
  ``Infinity`` (no JSON number: Python's ``json`` would take them) or a number
  beyond the float range; a missing, unknown or repeated field; a value of
  another type (a string, a bool or a list where a number belongs, a float
  where an integer does, ``null``); another protocol version; postcard that
  does not decode or has bytes after the message;
- ``non-finite value in <Type>.<field>``: a NaN or infinity in a float field
  of a postcard message (the only wire that can carry one).

Every check raises :class:`Refused`; nothing else escapes :func:`decode`.
Decoded messages are the JSON wire's dicts with the ids as integers:
``header = {"protocol_version": 5, "run_id": int, "tick": int, "sender": int}``.
"""

import json
import math
import re

from hmc_gym import _native, postcard

# The protocol crate's version (hmc_protocol::PROTOCOL_VERSION).
PROTOCOL_VERSION = _native.PROTOCOL_VERSION
MAX_RUN_MESSAGE_BYTES = 64 * 1024

POSTCARD = "application/x-postcard"
JSON = "application/json"
# Zenoh's default encoding (a bare put) and none at all are read as postcard.
_POSTCARD_MIMES = (POSTCARD, "zenoh/bytes", "")


class Refused(Exception):
    """A payload that is not a message to act on: ``cause`` is what it is
    counted under, ``detail`` what the log says of the first of its cause."""

    def __init__(self, cause, detail):
        super().__init__(f"{cause}: {detail}")
        self.cause = cause
        self.detail = detail


class _Malformed(Exception):
    """The reason a value is not of its type (the decoder's words)."""


# The shapes of the messages an agent reads, as serde derives them.
U16, U32, U64 = ("uint", 16), ("uint", 32), ("uint", 64)
F64 = ("f64",)
STRING = ("string",)
SESSION = ("session",)
WIDE_ID = ("wide_id",)  # a u64: a number or a decimal string in JSON
HEADER = ("struct", "Header", (("protocol_version", U16), ("run_id", WIDE_ID), ("tick", U64), ("sender", SESSION)))
FORCE_SAMPLE = ("struct", "ForceSample", (("header", HEADER), ("time_s", F64), ("force_n", F64)))
MEMBERS = ("struct", "Members", (("plant", SESSION), ("agents", ("array", SESSION, 2)), ("supervisor", SESSION)))
RUN_SPEC = (
    "struct",
    "RunSpec",
    (
        ("config_toml", STRING),
        ("clock", ("enum", "Clock", (("Lockstep", None), ("Realtime", None)))),
        ("tick_timeout_ms", U64),
        ("agents", ("enum", "AgentStart", (("Fresh", None), ("Continue", None)))),
        ("members", MEMBERS),
    ),
)
COMMAND_KIND = (
    "enum",
    "CommandKind",
    (
        ("Start", RUN_SPEC),
        ("Go", None),
        ("Stop", ("struct", "Stop", (("reason", STRING),))),
        ("Report", None),
    ),
)
COMMAND = ("struct", "Command", (("header", HEADER), ("kind", COMMAND_KIND)))

SHAPES = {"ForceSample": FORCE_SAMPLE, "Command": COMMAND}
_POSTCARD_DECODERS = {"ForceSample": postcard.decode_force_sample, "Command": postcard.decode_command}

_DECIMAL = re.compile(r"\+?[0-9]+\Z")  # what Rust's u64::from_str takes
_HEX = re.compile(r"[0-9a-fA-F]{1,32}\Z")


def session_id(text):
    """The session of a hex id of 1 to 32 digits, either case (as Zenoh's
    clients print it, without leading zeros, or as hmc writes it, with them);
    ``ValueError`` for anything else."""
    if not isinstance(text, str) or not _HEX.match(text):
        raise ValueError(f"{text!r}: expected a session id of 1 to 32 hex digits")
    return int(text, 16)


def _what(value):
    """A value as serde names it in an "invalid type" message."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"boolean `{str(value).lower()}`"
    if isinstance(value, int):
        return f"integer `{value}`"
    if isinstance(value, float):
        return f"floating point `{value!r}`"
    if isinstance(value, str):
        return f"string {json.dumps(value)}"
    if isinstance(value, list):
        return "a sequence"
    return "a map"


def _check(shape, value, path):
    """`value` (as JSON decodes it) checked against `shape`: the value with
    ids as integers and floats as floats; ``_Malformed`` names what is wrong
    and where (`path`: the field's, with dots)."""
    kind = shape[0]
    if not path and kind == "struct":
        path = shape[1]
    if kind == "uint":
        bits = shape[1]
        if isinstance(value, bool) or not isinstance(value, int):
            raise _Malformed(f"{path}: invalid type: {_what(value)}, expected u{bits}")
        if not 0 <= value < 1 << bits:
            raise _Malformed(f"{path}: invalid value: integer `{value}`, expected u{bits}")
        return value
    if kind == "f64":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _Malformed(f"{path}: invalid type: {_what(value)}, expected f64")
        try:
            # JSON has no non-finite number (the parser refuses NaN, Infinity
            # and overflows); postcard's are refused after the decoding.
            return float(value)
        except OverflowError:
            raise _Malformed(f"{path}: number out of range") from None
    if kind == "string":
        if not isinstance(value, str):
            raise _Malformed(f"{path}: invalid type: {_what(value)}, expected a string")
        try:
            value.encode("utf-8")  # a lone surrogate (\\ud800) is no Rust string
        except UnicodeEncodeError:
            raise _Malformed(f"{path}: lone surrogate in a string") from None
        return value
    if kind == "session":
        try:
            return session_id(value)
        except ValueError as error:
            raise _Malformed(f"{path}: {error}") from None
    if kind == "wide_id":
        if isinstance(value, str):
            if not _DECIMAL.match(value) or int(value) >= 1 << 64:
                raise _Malformed(f"{path}: {value!r} is no u64")
            return int(value)
        return _check(U64, value, path)
    if kind == "array":
        item, length = shape[1], shape[2]
        if not isinstance(value, list):
            raise _Malformed(f"{path}: invalid type: {_what(value)}, expected an array of length {length}")
        if len(value) != length:
            raise _Malformed(f"{path}: invalid length {len(value)}, expected an array of length {length}")
        return [_check(item, v, f"{path}[{k}]") for k, v in enumerate(value)]
    if kind == "struct":
        name, fields = shape[1], shape[2]
        if not isinstance(value, dict):
            raise _Malformed(f"{path}: invalid type: {_what(value)}, expected struct {name}")
        known = dict(fields)
        for key in value:
            if key not in known:
                raise _Malformed(f"{path}: unknown field `{key}`, expected one of {', '.join(known)}")
        out = {}
        for key, field in fields:
            if key not in value:
                raise _Malformed(f"{path}: missing field `{key}`")
            out[key] = _check(field, value[key], f"{path}.{key}")
        return out
    if kind == "enum":
        name, variants = shape[1], dict(shape[2])
        if isinstance(value, str):
            if value not in variants:
                raise _Malformed(f"{path}: unknown variant `{value}` of {name}")
            if variants[value] is not None:
                raise _Malformed(f"{path}: invalid type: unit variant, expected variant {value} with content")
            return value
        if isinstance(value, dict) and len(value) == 1:
            ((variant, content),) = value.items()
            if variant not in variants:
                raise _Malformed(f"{path}: unknown variant `{variant}` of {name}")
            inner = variants[variant]
            if inner is None:  # serde takes {"Go": null} for the unit variant "Go"
                if content is not None:
                    raise _Malformed(f"{path}: invalid type: {_what(content)}, expected unit")
                return variant
            return {variant: _check(inner, content, f"{path}.{variant}")}
        raise _Malformed(f"{path}: invalid type: {_what(value)}, expected enum {name}")
    raise AssertionError(f"no such shape {shape!r}")


def _no_constant(name):
    raise _Malformed(f"{name} is no JSON number")


def _finite_float(text):
    value = float(text)
    if not math.isfinite(value):
        raise _Malformed(f"number out of range: {text}")
    return value


def _no_repeats(pairs):
    seen = {}
    for key, value in pairs:
        if key in seen:
            raise _Malformed(f"duplicate field `{key}`")
        seen[key] = value
    return seen


def _parse_json(payload):
    """JSON as serde_json reads it: UTF-8, no NaN or Infinity, no float out of
    range, no repeated key, nothing after the value."""
    try:
        text = bytes(payload).decode("utf-8")
    except UnicodeDecodeError as error:
        raise _Malformed(f"not UTF-8: {error}") from None
    try:
        return json.loads(text, parse_constant=_no_constant, parse_float=_finite_float, object_pairs_hook=_no_repeats)
    except _Malformed:
        raise
    except (ValueError, RecursionError) as error:  # json.JSONDecodeError is a ValueError
        raise _Malformed(str(error)) from None


def _finite(shape, value, path):
    """The path of the first non-finite float of a decoded `value`, if any."""
    kind = shape[0]
    if kind == "f64":
        return None if math.isfinite(value) else path
    if kind == "struct":
        for key, field in shape[2]:
            found = _finite(field, value[key], f"{path}.{key}")
            if found:
                return found
    elif kind == "array":
        for k, v in enumerate(value):
            found = _finite(shape[1], v, f"{path}[{k}]")
            if found:
                return found
    elif kind == "enum" and isinstance(value, dict):
        ((variant, content),) = value.items()
        return _finite(dict(shape[2])[variant], content, f"{path}.{variant}")
    return None


def _parse_encoding(encoding, type_name):
    """The wire of `encoding` for a `type_name`, as ``parse_encoding`` and
    ``decode_as`` read it; ``_Malformed`` for another format, message or version."""
    mime, _, schema = encoding.partition(";")
    if mime in _POSTCARD_MIMES:
        wire = "postcard"
    elif mime == JSON:
        wire = "json"
    else:
        raise _Malformed(f"{type_name} expected, but the sample's encoding is {encoding!r}")
    if schema:
        name, dot_v, version = schema.removeprefix("hmc.").rpartition(".v")
        if not schema.startswith("hmc.") or not dot_v or name != type_name:
            raise _Malformed(f"{type_name} expected, but the sample's encoding is {encoding!r}")
        if not _DECIMAL.match(version) or int(version) >= 1 << 16:
            raise _Malformed(f"{type_name} expected, but the sample's encoding is {encoding!r}")
        if int(version) != PROTOCOL_VERSION:
            raise _Malformed(f"{type_name} of protocol version {int(version)}, this build speaks version {PROTOCOL_VERSION}")
    return wire


def decode(encoding, payload, type_name):
    """The message of a payload (bytes) of a sample with `encoding` (its
    string), as a `type_name` ("ForceSample" or "Command"); raises
    :class:`Refused` with the cause of the Rust agent."""
    if len(payload) > MAX_RUN_MESSAGE_BYTES:
        raise Refused(
            f"oversized {type_name}",
            f"{type_name} payload of {len(payload)} bytes, over the limit of {MAX_RUN_MESSAGE_BYTES} bytes",
        )
    shape = SHAPES[type_name]
    try:
        wire = _parse_encoding(str(encoding), type_name)
        if wire == "json":
            value = _parse_json(payload)
            header = value.get("header") if isinstance(value, dict) else None
            version = header.get("protocol_version") if isinstance(header, dict) else None
            if isinstance(version, int) and not isinstance(version, bool) and version != PROTOCOL_VERSION:
                raise _Malformed(f"{type_name} of protocol version {version}, this build speaks version {PROTOCOL_VERSION}")
        else:
            value = _POSTCARD_DECODERS[type_name](bytes(payload))
            if value["header"]["protocol_version"] != PROTOCOL_VERSION:
                raise _Malformed(
                    f"{type_name} of protocol version {value['header']['protocol_version']}, "
                    f"this build speaks version {PROTOCOL_VERSION}"
                )
        message = _check(shape, value, "")
    except (_Malformed, postcard.DecodeError, UnicodeDecodeError) as error:
        raise Refused(f"malformed {type_name}", f"malformed {type_name} payload ({len(payload)} bytes): {error}") from None
    where = _finite(shape, message, type_name)
    if where:
        raise Refused(f"non-finite value in {where}", f"{where} is not finite")
    return message
