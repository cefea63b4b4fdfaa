"""The Python client of the distributed ENS-LSR: one session, typed plan replies.

    with Client("tcp/127.0.0.1:7447") as c:
        reply = c.plan(start, goal, deadline=2.0)
        for p in reply.plans:  # SelectedPlan: member, index, score, plan
            ...

A service's error reply raises :class:`~enslsr.errors.RemoteError` (NO_MEMBERS, BAD_IMAGE,
DEADLINE, ...); a failure of the transport itself (no router, no aggregator answering, the
query timed out in Zenoh) raises :class:`~enslsr.errors.TransportError`. Both carry a
``code`` and a one-line message. Bad arguments are refused before anything is sent:
:class:`~enslsr.errors.ConfigError` for a setting (deadline, quorum, images, ...) and
:class:`~enslsr.errors.WireError` (an ``InputError``) for an image or action that cannot
travel. A bad ``method`` is the aggregator's to judge (RemoteError BAD_MESSAGE). All of
them are :class:`~enslsr.errors.EnslsrError`.
"""

from __future__ import annotations

import uuid

import numpy as np

from enslsr import wire
from enslsr.defaults import DEFAULT_ENDPOINT, DEFAULT_ENSEMBLE, DEFAULT_METHOD
from enslsr.errors import Code, ConfigError, RemoteError, TransportError, WireError, check_int
from enslsr.plan import avoided_actions, image_kind
from enslsr.runtime.transport import (
    CONNECT_TIMEOUT_MS,
    MAX_QUERY_PAYLOAD,
    config_endpoints,
    open_session,
    router_connected,
    tcp_listening,
    zenoh_config,
)
from enslsr.wire import PlanReply, PlanRequest, Status

GRACE_S = 1.0  # how long past the deadline the client waits for the aggregator's reply


def _number(value) -> bool:
    """An int or float (a bool is neither here)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


class Client:
    """A context-managed Zenoh session that asks the aggregator of one ensemble."""

    def __init__(
        self,
        connect: str | list[str] | None = None,
        *,
        ensemble: str = DEFAULT_ENSEMBLE,
        config_file: str | None = None,
        connect_timeout: float = CONNECT_TIMEOUT_MS / 1000,
    ) -> None:
        """``connect``: the router's endpoints; by default those of ``config_file`` when one
        is given (a deployment's ``client.json5`` names its router), else
        ``DEFAULT_ENDPOINT``. Endpoints given here replace the file's.
        ``connect_timeout``: seconds to reach the router before NO_AGGREGATOR (short by
        default, so a wrong endpoint fails fast; longer on a heavily loaded machine)."""
        import zenoh

        self._z = zenoh
        self._closed = False
        try:
            self.ensemble = wire.check_name(ensemble, "ensemble")
        except WireError as e:
            raise ConfigError(e.message, "ensemble") from None
        if connect is None:
            connect = [] if config_file else [DEFAULT_ENDPOINT]
        endpoints = [connect] if isinstance(connect, str) else list(connect)
        if not endpoints and not config_file:
            raise ConfigError(
                "no router to connect to: give its endpoint (connect=) or a config file "
                "that names it (config_file=)",
                "connect",
            )
        if not isinstance(connect_timeout, (int, float)) or not 0 < connect_timeout <= 600:
            raise ConfigError(
                f"connect_timeout must be in (0, 600] seconds, got {connect_timeout!r}",
                "connect_timeout",
            )
        cfg = zenoh_config(
            "client",
            connect=endpoints,
            config_file=config_file,
            lease_ms=None,
            connect_timeout_ms=round(connect_timeout * 1000),
        )
        if not endpoints:  # the file's (zenoh_config refuses a file that names none)
            endpoints = config_endpoints(cfg, "connect", "client")
        where = self.where = ", ".join(endpoints)
        try:
            self.session = open_session(cfg, f"cannot reach a Zenoh router at {where}")
        except TransportError as e:
            if not any(tcp_listening(ep) for ep in endpoints):
                raise
            raise TransportError(  # something listens there, but no session came of it
                e.code,
                f"{e.message}; something listens there but refused the session: a router "
                "with access control (deploy up --secure) admits only clients with its "
                "credentials, so pass its client config (--config, config_file=)",
            ) from None

    def _router_lost(self) -> TransportError:
        return TransportError(
            Code.NO_AGGREGATOR,
            f"the connection to the router was lost ({self.where}); the client reconnects "
            "by itself once the router is back",
        )

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.session.close()
        self._closed = True

    def _open(self) -> None:
        if self._closed:
            raise ConfigError("this Client is closed; open a new one", "client")

    def plan(
        self,
        start: np.ndarray,
        goal: np.ndarray,
        *,
        deadline: float = wire.DEFAULT_DEADLINE_MS / 1e3,
        max_plans: int = wire.DEFAULT_MAX_PLANS,
        images: bool | str = "both",
        min_members: int = 1,
        method: str = DEFAULT_METHOD,
        quorum: int = 0,
        grace: float = 0.0,
        avoid_first=(),
    ) -> PlanReply:
        """Plans from ``start`` to ``goal`` ((S, S, 3) RGB images, uint8 or float in [0, 1]),
        answered within about ``deadline`` seconds; raises RemoteError or TransportError
        with a code otherwise, ConfigError or WireError for a bad argument (the module's
        docstring).
        ``images``: which pictures the plans carry, ``decoded`` (the decoder's image of each
        node), ``observed`` (a real observation of each node), ``both`` (True) or ``none``
        (False). Gather policy: ``quorum`` 0 waits for every live member; ``quorum`` q > 0
        has the aggregator select once q members answered and ``grace`` more seconds
        passed, so one slow member does not set every query's latency (the late ones are
        listed missing). ``avoid_first``: actions (K, A) no selected plan may begin with; the
        aggregator selects among the other candidates (a closed loop passes the
        pick-and-place it has just executed)."""
        # checked here, not sent when bad; a float image travels as the uint8 image the
        # aggregator and the in-process planner make of it (the same conversion)
        start, goal = (
            wire.check_image(np.asarray(x), w) for x, w in ((start, "start"), (goal, "goal"))
        )
        avoid = avoided_actions(avoid_first)
        if not _number(deadline) or not 1e-3 <= deadline <= wire.MAX_DEADLINE_MS / 1e3:
            raise ConfigError(
                f"deadline must be in [0.001, {wire.MAX_DEADLINE_MS / 1e3:g}] seconds, "
                f"got {deadline!r}",
                "deadline",
            )
        max_plans = check_int("max_plans", max_plans, 1, wire.MAX_PLANS)  # numpy ints too
        check_int("quorum", quorum, 0)
        check_int("min_members", min_members, 0)
        if not _number(grace):
            raise ConfigError(f"grace must be a number of seconds, got {grace!r}", "grace")
        if not 0.0 <= float(grace) <= float(deadline):
            raise ConfigError(
                f"grace must be in [0, deadline {deadline}] seconds, got {grace!r}", "grace"
            )
        req = PlanRequest(
            start,
            goal,
            int(deadline * 1e3),
            max_plans,
            image_kind(images),
            min_members,
            method,
            uuid.uuid4().hex[:16],
            quorum=quorum,
            grace_ms=int(round(float(grace) * 1e3)),
            avoid_first=tuple(tuple(a) for a in avoid.tolist()) if avoid.size else (),
        )
        return PlanReply.decode(self.request(req.encode(), deadline))

    def request(self, payload: bytes, deadline: float) -> bytes:
        """Send raw request bytes to the ensemble's plan key; the raw reply, or an error.

        Public so tests and tools can send malformed requests on purpose; one over the
        routers' size limit (:data:`~enslsr.runtime.transport.MAX_QUERY_PAYLOAD`), which
        they would drop unanswered, is refused here with TOO_LARGE.
        """
        self._open()
        if len(payload) > MAX_QUERY_PAYLOAD:
            raise WireError(
                Code.TOO_LARGE,
                f"request of {len(payload)} bytes is over the routers' {MAX_QUERY_PAYLOAD}-byte "
                "limit: they drop it without a reply",
            )
        key = wire.plan_key(self.ensemble)
        errors: list[RemoteError | TransportError] = []
        replies = self.session.get(
            key,
            payload=payload,
            target=self._z.QueryTarget.ALL,
            consolidation=self._z.ConsolidationMode.NONE,
            express=True,
            timeout=deadline + GRACE_S,
        )
        for r in replies:
            if r.ok is not None:
                return r.ok.payload.to_bytes()
            errors.append(wire.decode_error(r.err.payload.to_bytes()))
        remote = [e for e in errors if isinstance(e, RemoteError)]
        real = [e for e in remote if e.code != Code.UNKNOWN_ENSEMBLE]
        if real:
            raise real[0]
        if not router_connected(self.session):  # the router went away, not the aggregator
            raise self._router_lost()
        if any(isinstance(e, TransportError) for e in errors):
            raise TransportError(
                Code.DEADLINE,
                f"no answer from the aggregator of {self.ensemble!r} within "
                f"{deadline + GRACE_S:.1f} s",
            )
        if remote:
            raise remote[0]
        raise TransportError(
            Code.NO_AGGREGATOR,
            f"no aggregator answers on {key}; start one for ensemble {self.ensemble!r} "
            "connected to the same router",
        )

    def status(self, timeout: float = 2.0) -> Status:
        """The aggregator's roster, fingerprint and counters."""
        self._open()
        if not _number(timeout) or not 0 < timeout <= 600:
            raise ConfigError(f"timeout must be in (0, 600] seconds, got {timeout!r}", "timeout")
        for r in self.session.get(wire.status_key(self.ensemble), timeout=timeout):
            if r.ok is not None:
                return Status.decode(r.ok.payload.to_bytes())
        if not router_connected(self.session):
            raise self._router_lost()
        raise TransportError(
            Code.NO_AGGREGATOR, f"no aggregator answers for ensemble {self.ensemble!r}"
        )
