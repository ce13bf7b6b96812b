#!/usr/bin/env python3
"""An hmc agent in Python: takes part in a run in place of `hmc-agent --id N`.

It speaks the JSON wire (`application/json;hmc.<Type>.v2`, schemas in the
repository's `schemas/`) with Eclipse Zenoh's Python API and nothing else, and
follows the same protocol as the Rust agent:

1. declare the liveliness token `NS/alive/agent/N/<session>` (the claim of the role);
2. on the supervisor's `Start`, check that the run names this session as agent N,
   then announce `Ready` on `NS/agent/N/status`;
3. answer every force sample of the run on `NS/plant/force/N`, tick by tick, with
   a `Correction` on `NS/agent/N/correction` carrying the sample's tick;
4. exit on `Stop` (or when the plant leaves after the last tick).

The policy here is the baseline controller: `dx = 0` at every tick, with the
reward of paper eq. (6) reported beside it. Put your learner in `policy()`.

The system must publish JSON for this agent to read it: start the other
processes with `--wire json` (e.g. `hmc launch --wire json ...`, or each of
`hmc-plant`, `hmc-agent`, `hmc supervise`).

    pip install eclipse-zenoh==1.10.2
    python3 hmc_agent.py --id 2 -e tcp/127.0.0.1:7447 -e tcp/127.0.0.1:7448
"""

import argparse
import json
import queue
import sys
import threading
import time

import zenoh

PROTOCOL_VERSION = 2


def encoding(type_name):
    """The Zenoh encoding of a message type on the JSON wire."""
    return f"application/json;hmc.{type_name}.v{PROTOCOL_VERSION}"


def reward(force_n):
    """Paper eq. (6): piecewise linear in |F|, in the same operations as the
    Rust agent, so the figure is the same bit for bit."""
    f = abs(force_n)
    if f < 10.0:
        return f * -0.05 + 1.0
    if f < 50.0:
        return f * -0.0075 + 0.575
    if f < 100.0:
        return f * -0.004 + 0.4
    return 0.0


def policy(force_n):
    """The correction (mm) for a measured force (N): the baseline, dx = 0."""
    return 0.0


class Agent:
    def __init__(self, session, namespace, agent_id):
        self.session = session
        self.id = agent_id
        # The protocol's session id: the Zenoh id as 32 hex digits.
        self.me = str(session.zid()).rjust(32, "0")
        self.run = None  # (run_id, members) of the run taken part in
        self.next_tick = 0
        self.lock = threading.Lock()
        self.events = queue.Queue()
        self.refused = {}
        ns = namespace
        self.correction = session.declare_publisher(
            f"{ns}/agent/{agent_id}/correction",
            encoding=zenoh.Encoding(encoding("Correction")),
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME,
            express=True,
        )
        self.status = session.declare_publisher(
            f"{ns}/agent/{agent_id}/status",
            encoding=zenoh.Encoding(encoding("Status")),
        )
        self.subscribers = [
            session.declare_subscriber(f"{ns}/supervisor/command", self.on_command),
            session.declare_subscriber(f"{ns}/plant/force/{agent_id}", self.on_force),
            session.liveliness().declare_subscriber(f"{ns}/alive/plant/*", self.on_plant),
        ]
        self.token = session.liveliness().declare_token(
            f"{ns}/alive/agent/{agent_id}/{self.me}"
        )

    def header(self, run_id, tick):
        # Run ids go beyond 2^53: a decimal string, as every hmc process sends them.
        return {
            "protocol_version": PROTOCOL_VERSION,
            "run_id": str(run_id),
            "tick": tick,
            "sender": self.me,
        }

    def refuse(self, cause, detail):
        count = self.refused.get(cause, 0)
        self.refused[cause] = count + 1
        if count == 0:
            print(f"agent {self.id}: refused a sample ({cause}): {detail}", file=sys.stderr)

    @staticmethod
    def decode(sample, type_name):
        """The message of a sample, or None when it is not JSON of `type_name`."""
        if str(sample.encoding) != encoding(type_name):
            return None
        message = json.loads(sample.payload.to_bytes())
        if message["header"]["protocol_version"] != PROTOCOL_VERSION:
            return None
        return message

    def on_command(self, sample):
        try:
            command = self.decode(sample, "Command")
        except (ValueError, KeyError, TypeError) as error:
            command, detail = None, str(error)
        else:
            detail = str(sample.encoding)
        if command is None:
            self.refuse("malformed Command", detail)
            return
        self.events.put(("command", command))

    def on_plant(self, sample):
        if sample.kind == zenoh.SampleKind.DELETE:
            self.events.put(("plant left", str(sample.key_expr).rsplit("/", 1)[-1]))

    def on_force(self, sample):
        """The fast path: answered in Zenoh's callback, as the Rust agent does."""
        try:
            force = self.decode(sample, "ForceSample")
        except (ValueError, KeyError, TypeError):
            force = None
        if force is None:
            self.refuse("malformed ForceSample", str(sample.encoding))
            return
        header = force["header"]
        with self.lock:
            if self.run is None:
                self.refuse("no run", f"force for run {header['run_id']}")
                return
            run_id, members = self.run
            if header["sender"] != members["plant"] or int(header["run_id"]) != run_id:
                self.refuse("not this run's plant", json.dumps(header))
                return
            if header["tick"] != self.next_tick:
                self.refuse("out of order", f"tick {header['tick']}, expected {self.next_tick}")
                return
            self.next_tick += 1
        force_n = force["force_n"]
        correction = {
            "header": self.header(run_id, header["tick"]),
            "dx_mm": policy(force_n),
            "mu_mm": 0.0,
            "sigma_mm": 0.0,
            "reward": reward(force_n),
            "reward_estimate": 0.0,
            "clipped": False,
        }
        self.correction.put(json.dumps(correction))

    def report(self, run_id, kind):
        status = {
            "header": self.header(run_id, 0),
            "role": {"Agent": self.id},
            "kind": kind,
        }
        self.status.put(json.dumps(status))

    def on_start(self, run_id, spec, sender):
        """A run's start: take part if it names this session as agent N."""
        members = spec["members"]
        if members["supervisor"] != sender:
            self.refuse("start naming another supervisor", sender)
            return True
        holder = members["agents"][self.id - 1]
        if holder != self.me:
            print(
                f"agent {self.id}: another process holds agent {self.id} in run {run_id}: "
                f"session {holder} (this one is {self.me})",
                file=sys.stderr,
            )
            return False
        with self.lock:
            if self.run is None or self.run[0] != run_id:
                self.run = (run_id, members)
                self.next_tick = 0
        # The first correction must not be lost before the route to the plant exists.
        deadline = time.monotonic() + 10.0
        while not self.correction.matching_status.matching:
            if time.monotonic() > deadline:
                print(f"agent {self.id}: nobody reads the corrections", file=sys.stderr)
                return False
            time.sleep(0.005)
        self.report(run_id, "Ready")
        print(f"agent {self.id}: ready for run {run_id}", file=sys.stderr)
        return True

    def serve(self, wait_s):
        """Follows the supervisor until it says stop; the exit code."""
        while True:
            try:
                what, event = self.events.get(timeout=wait_s if self.run is None else None)
            except queue.Empty:
                print(f"agent {self.id}: no command within {wait_s:.0f} s", file=sys.stderr)
                return 1
            if what == "plant left":
                if self.run is not None and event == self.run[1]["plant"]:
                    print(f"agent {self.id}: the plant left", file=sys.stderr)
                    return 0
                continue
            header, kind = event["header"], event["kind"]
            run_id, sender = int(header["run_id"]), header["sender"]
            if self.run is not None and sender != self.run[1]["supervisor"]:
                self.refuse("command from a session that is not the supervisor", sender)
                continue
            if isinstance(kind, dict) and "Start" in kind:
                if not self.on_start(run_id, kind["Start"], sender):
                    return 1
            elif isinstance(kind, dict) and "Stop" in kind:
                reason = kind["Stop"]["reason"]
                if reason:
                    print(f"agent {self.id}: stopped by the supervisor: {reason}", file=sys.stderr)
                return 1 if reason else 0
            # "Go": nothing to do, the plant's first force sample starts the run.


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--id", type=int, choices=[1, 2], required=True, help="actuator: 1 or 2")
    parser.add_argument("-e", "--connect", action="append", default=[], metavar="ENDPOINT",
                        help="Zenoh endpoint to connect to (repeatable)")
    parser.add_argument("--namespace", default="hmc", help="key-expression namespace")
    parser.add_argument("--wait-timeout", type=float, default=60.0,
                        help="how long to wait for the supervisor (s)")
    args = parser.parse_args()

    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("connect/endpoints", json.dumps(args.connect))
    config.insert_json5("listen/endpoints", "[]")
    config.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(config) as session:
        agent = Agent(session, args.namespace, args.id)
        print(f"agent {args.id}: up as session {agent.me}, waiting for the supervisor",
              file=sys.stderr)
        code = agent.serve(args.wait_timeout)
        for cause, count in agent.refused.items():
            print(f"agent {args.id}: refused {count} sample(s): {cause}", file=sys.stderr)
    sys.exit(code)


if __name__ == "__main__":
    main()
