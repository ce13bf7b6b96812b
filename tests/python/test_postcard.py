"""hmc_gym's postcard codec against the protocol crate's golden bytes
(crates/protocol/src/tests.rs, GOLDEN: one sample of every message)."""

import pytest

from hmc_gym import postcard

HEADER = {"protocol_version": 5, "run_id": str(0x55AA), "tick": 12_000, "sender": f"{0x0123456789ABCDEF:032x}"}
GOLDEN = {
    "ForceSample": "05aaab01e05def9bafcdf8acd19101000000000000e03f00000000000000c0",
    "Correction": "05aaab01e05def9bafcdf8acd19101000000000000c03f000000000000d03f000000000000e03f"
    "000000000000e83f000000000000f03f01",
    "Command": "05aaab01e05def9bafcdf8acd1910100075b747269616c5d01d00f0101020304",
    "Command (Report)": "05aaab01e05def9bafcdf8acd1910103",
    "Status (AgentDone)": "05aaab01e05def9bafcdf8acd19101010103020d6e6f742074686520706c616e74ac020a7374616c65207469636b01",
}


def test_decodes_the_golden_force_sample_and_command():
    assert postcard.decode_force_sample(bytes.fromhex(GOLDEN["ForceSample"])) == {
        "header": HEADER,
        "time_s": 0.5,
        "force_n": -2.0,
    }
    session = lambda n: f"{n:032x}"  # noqa: E731
    assert postcard.decode_command(bytes.fromhex(GOLDEN["Command"])) == {
        "header": HEADER,
        "kind": {
            "Start": {
                "config_toml": "[trial]",
                "clock": "Realtime",
                "tick_timeout_ms": 2000,
                "agents": "Continue",
                "members": {"plant": session(1), "agents": [session(2), session(3)], "supervisor": session(4)},
            }
        },
    }


def test_decodes_the_golden_report_command():
    assert postcard.decode_command(bytes.fromhex(GOLDEN["Command (Report)"])) == {"header": HEADER, "kind": "Report"}


def test_encodes_the_golden_agent_done_status():
    refusals = [{"cause": "not the plant", "count": 300}, {"cause": "stale tick", "count": 1}]
    message = {"header": HEADER, "role": {"Agent": 1}, "kind": {"AgentDone": {"refusals": refusals}}}
    assert postcard.encode_status(message).hex() == GOLDEN["Status (AgentDone)"]


def test_encodes_the_golden_correction():
    message = {"header": HEADER, "dx_mm": 0.125, "mu_mm": 0.25, "sigma_mm": 0.5, "reward": 0.75,
               "reward_estimate": 1.0, "clipped": True}
    assert postcard.encode_correction(message).hex() == GOLDEN["Correction"]


@pytest.mark.parametrize("cut", [1, 5, 20, 30])
def test_refuses_short_long_and_impossible_bytes(cut):
    data = bytes.fromhex(GOLDEN["ForceSample"])
    with pytest.raises(postcard.DecodeError):
        postcard.decode_force_sample(data[:cut])
    with pytest.raises(postcard.DecodeError, match="after the message"):
        postcard.decode_force_sample(data + b"\x00")
    command = bytearray.fromhex(GOLDEN["Command"])
    command[15] = 9  # the variant, after the 15 bytes of the header
    with pytest.raises(postcard.DecodeError, match="variant 9"):
        postcard.decode_command(bytes(command))
    with pytest.raises(postcard.DecodeError, match="16 bits"):
        postcard.decode_force_sample(b"\xff\xff\x07" + data[1:])
