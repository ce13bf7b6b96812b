"""The messages an agent reads and writes, in postcard: the compact wire of
the Rust processes (serde's shapes: unsigned integers as LEB128 varints,
``f64`` as 8 little-endian bytes, ``bool`` as one byte, strings and sequences
length-prefixed, enum variants by index, fixed arrays and structs field after
field). Decoded messages are the dicts of the JSON wire, so the agent's logic
is one for both wires. Only what an agent needs: ``ForceSample`` and
``Command`` in, ``Correction`` and ``Status`` (``Ready``, ``Failed``,
``AgentDone``) out."""

import struct


class DecodeError(ValueError):
    """The bytes are not a message of this shape."""


class _Reader:
    def __init__(self, data):
        self.data = memoryview(data)
        self.at = 0

    def varint(self, bits):
        """An unsigned integer of `bits` bits, as postcard reads it: at most
        ceil(bits / 7) bytes, the last of them without a continuation bit and
        with no bit beyond the type's."""
        value = 0
        for k in range((bits + 6) // 7):
            if self.at >= len(self.data):
                raise DecodeError("the message ends inside a number")
            byte = self.data[self.at]
            self.at += 1
            value |= (byte & 0x7F) << (7 * k)
            if not byte & 0x80:
                if value >> bits:
                    raise DecodeError(f"a number does not fit {bits} bits")
                return value
        raise DecodeError("a number is longer than its type")

    def f64(self):
        if self.at + 8 > len(self.data):
            raise DecodeError("the message ends inside a float")
        (value,) = struct.unpack_from("<d", self.data, self.at)
        self.at += 8
        return value

    def string(self):
        length = self.varint(64)
        if self.at + length > len(self.data):
            raise DecodeError("the message ends inside a string")
        text = bytes(self.data[self.at : self.at + length]).decode("utf-8")
        self.at += length
        return text

    def session(self):
        return f"{self.varint(128):032x}"

    def header(self):
        return {
            "protocol_version": self.varint(16),
            "run_id": str(self.varint(64)),
            "tick": self.varint(64),
            "sender": self.session(),
        }

    def end(self, message):
        if self.at != len(self.data):
            raise DecodeError(f"{len(self.data) - self.at} bytes after the message")
        return message


def _varint(value):
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _header(header):
    return (
        _varint(header["protocol_version"])
        + _varint(int(header["run_id"]))
        + _varint(header["tick"])
        + _varint(int(header["sender"], 16))
    )


def decode_force_sample(data):
    r = _Reader(data)
    return r.end({"header": r.header(), "time_s": r.f64(), "force_n": r.f64()})


_CLOCKS = ("Lockstep", "Realtime")
_AGENT_STARTS = ("Fresh", "Continue")


def decode_command(data):
    r = _Reader(data)
    header = r.header()
    variant = r.varint(32)
    if variant == 0:
        spec = {
            "config_toml": r.string(),
            "clock": _pick(_CLOCKS, r.varint(32), "clock"),
            "tick_timeout_ms": r.varint(64),
            "agents": _pick(_AGENT_STARTS, r.varint(32), "agent start"),
        }
        spec["members"] = {"plant": r.session(), "agents": [r.session(), r.session()], "supervisor": r.session()}
        kind = {"Start": spec}
    elif variant == 1:
        kind = "Go"
    elif variant == 2:
        kind = {"Stop": {"reason": r.string()}}
    elif variant == 3:
        kind = "Report"
    else:
        raise DecodeError(f"command variant {variant}: expected 0 (Start), 1 (Go), 2 (Stop) or 3 (Report)")
    return r.end({"header": header, "kind": kind})


def _pick(names, index, what):
    if index >= len(names):
        raise DecodeError(f"{what} variant {index}: expected one of {names}")
    return names[index]


def encode_correction(message):
    return (
        _header(message["header"])
        + struct.pack(
            "<ddddd",
            message["dx_mm"],
            message["mu_mm"],
            message["sigma_mm"],
            message["reward"],
            message["reward_estimate"],
        )
        + bytes([1 if message["clipped"] else 0])
    )


def _string(text):
    data = text.encode("utf-8")
    return _varint(len(data)) + data


def encode_status(message):
    """A status of an agent: ``Ready``, ``{"Failed": {"message": ...}}`` or
    ``{"AgentDone": {"refusals": [{"cause": ..., "count": ...}, ...]}}``."""
    role = message["role"]
    out = _header(message["header"]) + bytes([1, role["Agent"]])
    kind = message["kind"]
    if kind == "Ready":
        return out + _varint(0)
    if "AgentDone" in kind:
        refusals = kind["AgentDone"]["refusals"]
        out += _varint(3) + _varint(len(refusals))
        return out + b"".join(_string(r["cause"]) + _varint(r["count"]) for r in refusals)
    return out + _varint(2) + _string(kind["Failed"]["message"])
