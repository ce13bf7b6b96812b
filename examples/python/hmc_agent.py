#!/usr/bin/env python3
"""An hmc agent in Python: takes part in a run in place of `hmc-agent --id N`.

The agent's side of the protocol (docs/protocol.md: the liveliness token, the
start and `Ready`, one correction per force sample, the stop) is
`hmc_gym.serve`, on Eclipse Zenoh's Python API and the standard library
(crates/gym/python/hmc_gym/wire.py, the protocol in Python; the messages
encoded and decoded by the Rust protocol crate). This script gives it a policy: the baseline controller,
`dx = 0` at every tick. Put your learner in `policy()`: it gets the agent's
observation `[F(t), F(t - 10 ms)]` (N) and returns `[dx]` (mm).

    python3 -m venv .venv && .venv/bin/pip install ./crates/gym eclipse-zenoh==1.10.2
    .venv/bin/python examples/python/hmc_agent.py --id 2 -e tcp/127.0.0.1:7447 -e tcp/127.0.0.1:7448
"""

import argparse
import sys

import hmc_gym


def policy(observation):
    """The correction (mm) for the agent's observation: the baseline, dx = 0."""
    return [0.0]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--id", type=int, choices=[1, 2], required=True, help="actuator: 1 or 2")
    parser.add_argument("-e", "--connect", action="append", default=[], metavar="ENDPOINT",
                        help="Zenoh endpoint to connect to (repeatable)")
    parser.add_argument("--namespace", default="hmc", help="key-expression namespace")
    parser.add_argument("--wire", choices=["postcard", "json"], default="postcard",
                        help="what it publishes (it reads both)")
    parser.add_argument("--wait-timeout", type=float, default=60.0,
                        help="how long to wait for the supervisor (s)")
    args = parser.parse_args()
    sys.exit(hmc_gym.serve(policy, agent=args.id, connect=args.connect, wire=args.wire,
                           namespace=args.namespace, wait_timeout=args.wait_timeout))


if __name__ == "__main__":
    main()
