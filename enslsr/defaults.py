"""One source for the defaults that several parts of the project share.

The transport endpoint, the ensemble name and the selection methods are used by the
services, the client, the deployment, the command line and the experiments alike; each is
written here once.
"""

from __future__ import annotations

DEFAULT_PORT = 7447
DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"  # the local router, on loopback
DEFAULT_ENSEMBLE = "default"  # the ensemble name on the wire
METHODS = ("ensemble", "naive")  # ENS-LSR (Algorithm 1) or the union of every member's plans
DEFAULT_METHOD = "ensemble"
LEASE_MS = 2000  # a hung service is declared gone after this (Zenoh's link lease)
