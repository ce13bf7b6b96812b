"""A policy as an agent of the distributed system: ``serve`` takes the place
of ``hmc-agent --id I`` beside the real plant, the other agent and the
supervisor, on Eclipse Zenoh's Python API (``pip install eclipse-zenoh==1.10.2``,
the package's ``wire`` extra). It speaks the JSON wire
(``application/json;hmc.<Type>.v4``) and follows the agent's side of the
protocol of docs/protocol.md:

1. declare the liveliness token ``NS/alive/agent/I/<session>``;
2. on the supervisor's ``Start`` naming this session as agent I, check the run
   against the policy (an :class:`hmc_gym.Rlnn` refuses another configuration
   or seed), wait until the correction publisher is matched, report ``Ready``;
3. answer every force sample of the run, tick by tick, with the policy's
   correction for ``[F(t), F(t - dt)]``, from Zenoh's callback;
4. on ``Report`` of its run, report ``AgentDone`` with the samples it refused
   since the run's ``Start``, by cause;
5. return on ``Stop`` (0 after a normal end) or when the plant leaves.
"""

import json
import math
import queue
import sys
import threading
import time

from hmc_gym import postcard

PROTOCOL_VERSION = 4
_MIME = {"json": "application/json", "postcard": "application/x-postcard"}
_DECODERS = {"ForceSample": postcard.decode_force_sample, "Command": postcard.decode_command}
_ENCODERS = {"Correction": postcard.encode_correction, "Status": postcard.encode_status}


def _encoding(wire, type_name):
    return f"{_MIME[wire]};hmc.{type_name}.v{PROTOCOL_VERSION}"


def _reward(force_n):
    """Paper eq. (6), in the Rust agent's floating-point operations."""
    f = abs(force_n)
    if f < 10.0:
        return f * -0.05 + 1.0
    if f < 50.0:
        return f * -0.0075 + 0.575
    if f < 100.0:
        return f * -0.004 + 0.4
    return 0.0


def session_id(zid):
    """The protocol's session id of a Zenoh id: 32 hex digits (Python's
    ``str(zid)`` drops leading zeros)."""
    return str(zid).rjust(32, "0")


class _WireAgent:
    def __init__(self, zenoh, session, namespace, agent, policy, dx_max_mm, wire):
        import numpy as np

        self._np = np
        self.zenoh = zenoh
        self.id = agent
        self.policy = policy
        self.dx_max_mm = dx_max_mm
        self.wire = wire
        self.me = session_id(session.zid())
        self.run = None
        self.next_tick = 0
        self.previous = None
        self.lock = threading.RLock()  # on_force calls refuse() while it holds the lock
        self.events = queue.Queue()
        self.refused = {}
        self.run_refused = {}
        ns = namespace
        self.correction = session.declare_publisher(
            f"{ns}/agent/{agent}/correction",
            encoding=zenoh.Encoding(_encoding(wire, "Correction")),
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME,
            express=True,
        )
        self.status = session.declare_publisher(
            f"{ns}/agent/{agent}/status", encoding=zenoh.Encoding(_encoding(wire, "Status"))
        )
        self.subscribers = [
            session.declare_subscriber(f"{ns}/supervisor/command", self.on_command),
            session.declare_subscriber(f"{ns}/plant/force/{agent}", self.on_force),
            session.liveliness().declare_subscriber(f"{ns}/alive/plant/*", self.on_plant),
        ]
        self.token = session.liveliness().declare_token(f"{ns}/alive/agent/{agent}/{self.me}")

    def log(self, text):
        print(f"agent {self.id}: {text}", file=sys.stderr, flush=True)

    def header(self, run_id, tick):
        return {"protocol_version": PROTOCOL_VERSION, "run_id": str(run_id), "tick": tick, "sender": self.me}

    def refuse(self, cause, detail):
        """Counts a refusal (for the run's report too, during a run); logs the
        first of its cause."""
        with self.lock:
            count = self.refused.get(cause, 0)
            self.refused[cause] = count + 1
            if self.run is not None:
                self.run_refused[cause] = self.run_refused.get(cause, 0) + 1
        if count == 0:
            self.log(f"refused a sample ({cause}): {detail}")

    @staticmethod
    def decode(sample, type_name):
        """The message of a sample as the JSON wire's dict, or None when it is
        not a `type_name` of this protocol version on either wire."""
        encoding = str(sample.encoding)
        payload = sample.payload.to_bytes()
        if encoding == _encoding("json", type_name):
            message = json.loads(payload)
        elif encoding == _encoding("postcard", type_name):
            message = _DECODERS[type_name](payload)
        else:
            return None
        if message["header"]["protocol_version"] != PROTOCOL_VERSION:
            return None
        return message

    def put(self, publisher, type_name, message):
        """Publishes `message` (the JSON wire's dict) on the agent's wire."""
        if self.wire == "json":
            publisher.put(json.dumps(message))
        else:
            publisher.put(_ENCODERS[type_name](message))

    def on_command(self, sample):
        try:
            command = self.decode(sample, "Command")
        except (ValueError, KeyError, TypeError, UnicodeDecodeError):
            command = None
        if command is None:
            self.refuse("malformed Command", str(sample.encoding))
            return
        self.events.put(("command", command))

    def on_plant(self, sample):
        if sample.kind == self.zenoh.SampleKind.DELETE:
            self.events.put(("plant left", str(sample.key_expr).rsplit("/", 1)[-1]))

    def act(self, force_n):
        """The policy's correction and what the agent reports beside it."""
        previous = force_n if self.previous is None else self.previous
        self.previous = force_n
        action = self.policy(self._np.array([force_n, previous]))
        dx = float(self._np.asarray(action, dtype=self._np.float64).reshape(-1)[0])
        last = getattr(self.policy, "last", None)
        if isinstance(last, dict):  # an Rlnn: what its nets computed
            return {k: last[k] for k in ("dx_mm", "mu_mm", "sigma_mm", "reward", "reward_estimate", "clipped")}
        if not math.isfinite(dx):
            raise ValueError(f"the policy returned {dx}: expected a finite dx in mm")
        cut = min(max(dx, -self.dx_max_mm), self.dx_max_mm)
        return {"dx_mm": cut, "mu_mm": 0.0, "sigma_mm": 0.0, "reward": _reward(force_n),
                "reward_estimate": 0.0, "clipped": cut != dx}

    def on_force(self, sample):
        try:
            force = self.decode(sample, "ForceSample")
        except (ValueError, KeyError, TypeError, UnicodeDecodeError):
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
            try:
                fields = self.act(force["force_n"])
            except Exception as error:  # the policy's own failure ends the run
                self.events.put(("policy failed", f"{type(error).__name__}: {error}"))
                return
        self.put(self.correction, "Correction", {"header": self.header(run_id, header["tick"]), **fields})

    def report(self, run_id, kind):
        self.put(self.status, "Status", {"header": self.header(run_id, 0), "role": {"Agent": self.id}, "kind": kind})

    def on_start(self, run_id, spec, sender):
        members = spec["members"]
        if members["supervisor"] != sender:
            self.refuse("start naming another supervisor", sender)
            return True
        holder = members["agents"][self.id - 1]
        if holder != self.me:
            self.log(f"another process holds agent {self.id} in run {run_id}: session {holder} (this one is {self.me})")
            return False
        check = getattr(self.policy, "check_run", None)
        if check is not None:
            seed = _run_seed(spec["config_toml"])
            try:
                check(spec["config_toml"], seed)
            except ValueError as error:
                self.log(f"refuses run {run_id}: {error}")
                self.report(run_id, {"Failed": {"message": f"agent {self.id}: {error}"}})
                return False
        with self.lock:
            if self.run is None or self.run[0] != run_id:
                self.run = (run_id, members)
                self.next_tick = 0
                self.previous = None
                self.run_refused = {}
        deadline = time.monotonic() + 10.0
        while not self.correction.matching_status.matching:
            if time.monotonic() > deadline:
                self.log("nobody reads the corrections")
                return False
            time.sleep(0.005)
        self.report(run_id, "Ready")
        self.log(f"ready for run {run_id}")
        return True

    def serve(self, wait_s):
        while True:
            try:
                what, event = self.events.get(timeout=wait_s if self.run is None else None)
            except queue.Empty:
                self.log(f"no command within {wait_s:.0f} s")
                return 1
            if what == "policy failed":
                self.log(f"the policy failed: {event}")
                return 1
            if what == "plant left":
                if self.run is not None and event == self.run[1]["plant"]:
                    self.log("the plant left")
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
            elif kind == "Report":
                if self.run is not None and self.run[0] == run_id:
                    with self.lock:
                        refusals = [{"cause": c, "count": n} for c, n in sorted(self.run_refused.items())]
                    self.report(run_id, {"AgentDone": {"refusals": refusals}})
            elif isinstance(kind, dict) and "Stop" in kind:
                reason = kind["Stop"]["reason"]
                if reason:
                    self.log(f"stopped by the supervisor: {reason}")
                return 1 if reason else 0


def _run_seed(config_toml):
    """The seed of a run's configuration."""
    import tomllib

    return tomllib.loads(config_toml).get("trial", {}).get("seed", 0)


def serve(policy, agent, connect=(), listen=(), wire="postcard", namespace="hmc", wait_timeout=60.0, dx_max_mm=10.0):
    """Runs ``policy`` (``[F(t), F(t - dt)]`` -> ``dx`` in mm) as agent
    ``agent`` (1 or 2) of the distributed system until the run ends; returns
    the exit code (0 after a normal end). ``connect`` and ``listen`` are Zenoh
    endpoints (``tcp/127.0.0.1:7447``); multicast scouting is off. A policy's
    correction is cut to the envelope ``dx_max_mm`` (an Rlnn's own is used as
    it is). ``wire`` is what it publishes; it reads both."""
    if agent not in (1, 2):
        raise ValueError(f"agent={agent!r}: expected 1 or 2")
    if wire not in _MIME:
        raise ValueError(f"wire={wire!r}: expected \"postcard\" or \"json\"")
    try:
        import zenoh
    except ImportError as error:
        raise ImportError("hmc_gym.serve needs Eclipse Zenoh's Python API: pip install eclipse-zenoh==1.10.2") from error
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    config.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(config) as session:
        node = _WireAgent(zenoh, session, namespace, agent, policy, dx_max_mm, wire)
        node.log(f"up as session {node.me}, waiting for the supervisor")
        code = node.serve(wait_timeout)
        for cause, count in node.refused.items():
            node.log(f"refused {count} sample(s): {cause}")
    return code
