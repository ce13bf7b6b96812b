"""hmc_gym's postcard codec against the protocol crate's own encoder
(`hmc_gym._native.postcard_of`, the Rust processes' bytes): the messages an
agent decodes and encodes, each at the extremes of its fields. No byte is
copied here by hand; the protocol's version, keys and reward come from Rust
too."""

import json

import pytest

from hmc_gym import _native, postcard, receive, wire

SESSION = lambda n: f"{n:032x}"  # noqa: E731
HEADERS = [
    {"protocol_version": _native.PROTOCOL_VERSION, "run_id": str(0x55AA), "tick": 12_000, "sender": SESSION(0x0123456789ABCDEF)},
    {"protocol_version": _native.PROTOCOL_VERSION, "run_id": str(2**64 - 1), "tick": 2**64 - 1, "sender": SESSION(2**128 - 1)},
    {"protocol_version": _native.PROTOCOL_VERSION, "run_id": "0", "tick": 0, "sender": SESSION(0)},
]
FLOATS = [0.5, -2.0, -0.0, 5e-324, 1.7976931348623157e308, 1.0 / 3.0]


def rust(type_name, message):
    return _native.postcard_of(type_name, json.dumps(message))


@pytest.mark.parametrize("header", HEADERS)
@pytest.mark.parametrize("value", FLOATS)
def test_decodes_the_force_samples_rust_encodes(header, value):
    message = {"header": header, "time_s": value, "force_n": -value}
    assert postcard.decode_force_sample(rust("ForceSample", message)) == message


@pytest.mark.parametrize("header", HEADERS)
def test_decodes_the_commands_rust_encodes(header):
    start = {
        "Start": {
            "config_toml": "[trial]\nseed = 3 # \u00e9\U0001F916",
            "clock": "Realtime",
            "tick_timeout_ms": 2000,
            "agents": "Continue",
            "members": {"plant": SESSION(1), "agents": [SESSION(2), SESSION(3)], "supervisor": SESSION(2**128 - 1)},
        }
    }
    for kind in [start, "Go", "Report", {"Stop": {"reason": ""}}, {"Stop": {"reason": "\"quoted\" \U0001F916"}}]:
        message = {"header": header, "kind": kind}
        assert postcard.decode_command(rust("Command", message)) == message, kind


@pytest.mark.parametrize("header", HEADERS)
@pytest.mark.parametrize("value", FLOATS)
def test_encodes_corrections_as_rust_does(header, value):
    for clipped in [False, True]:
        message = {"header": header, "dx_mm": value, "mu_mm": -value, "sigma_mm": value / 3, "reward": 0.75,
                   "reward_estimate": -0.0, "clipped": clipped}
        assert postcard.encode_correction(message) == rust("Correction", message)


@pytest.mark.parametrize("header", HEADERS)
def test_encodes_statuses_as_rust_does(header):
    refusals = [{"cause": "not the plant", "count": 300}, {"cause": "stale tick", "count": 2**64 - 1}]
    for role in [{"Agent": 1}, {"Agent": 2}]:
        for kind in ["Ready", {"AgentDone": {"refusals": refusals}}, {"AgentDone": {"refusals": []}},
                     {"Failed": {"message": "policy raised \U0001F916"}}]:
            message = {"header": header, "role": role, "kind": kind}
            assert postcard.encode_status(message) == rust("Status", message), kind


@pytest.mark.parametrize("cut", [1, 5, 20, 30])
def test_refuses_short_long_and_impossible_bytes(cut):
    data = rust("ForceSample", {"header": HEADERS[0], "time_s": 0.5, "force_n": -2.0})
    with pytest.raises(postcard.DecodeError):
        postcard.decode_force_sample(data[:cut])
    with pytest.raises(postcard.DecodeError, match="after the message"):
        postcard.decode_force_sample(data + b"\x00")
    command = bytearray(rust("Command", {"header": HEADERS[0], "kind": "Report"}))
    command[15] = 9  # the variant, after the 15 bytes of the header
    with pytest.raises(postcard.DecodeError, match="variant 9"):
        postcard.decode_command(bytes(command))
    with pytest.raises(postcard.DecodeError, match="16 bits"):
        postcard.decode_force_sample(b"\xff\xff\x07" + data[1:])


def test_the_protocol_comes_from_rust():
    assert receive.PROTOCOL_VERSION == wire.PROTOCOL_VERSION == _native.PROTOCOL_VERSION >= 5
    keys = _native.agent_keys("lab/hmc", 2)
    assert keys["force"] == "lab/hmc/plant/force/2" and keys["correction"] == "lab/hmc/agent/2/correction"
    assert keys["alive"].format(session=SESSION(7)) == f"lab/hmc/alive/agent/2/{SESSION(7)}"
    assert keys["alive_supervisor"] == "lab/hmc/alive/supervisor/*"
    with pytest.raises(ValueError, match="agent=3"):
        _native.agent_keys("hmc", 3)
    # Eq. (6): 1 at no force, 0.5 at 10 N, 0.2 at 50 N, 0 from 100 N on, either sign.
    for force, reward in [(0.0, 1.0), (10.0, 0.5), (-50.0, 0.2), (100.0, 0.0), (1e9, 0.0)]:
        assert _native.reward(force) == pytest.approx(reward, abs=1e-12), force
    with pytest.raises(ValueError, match="not a message of the protocol"):
        _native.postcard_of("JobOffer", "{}")
