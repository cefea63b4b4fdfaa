"""The Python client of the distributed ENS-LSR: one session, typed plan results.

    with Client("tcp/127.0.0.1:7447") as c:
        result = c.plan(start, goal, deadline=2.0)
        for p in result.plans: ...

Every failure is a :class:`enslsr.wire.RemoteError` whose ``code`` says what happened
(NO_AGGREGATOR, NO_MEMBERS, DEADLINE, BAD_IMAGE, ...), with a one-line message.
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass

import numpy as np

from enslsr import wire
from enslsr.wire import Code, PlanReply, PlanRequest, RemoteError

GRACE_S = 1.0  # how long past the deadline the client waits for the aggregator's reply


@dataclass(frozen=True)
class Plan:
    """One selected plan: its member, the index among that member's plans, its score."""

    member: str
    index: int
    score: float | None
    nodes: tuple[int, ...]
    actions: np.ndarray  # (k, 4)
    latents: np.ndarray  # (k + 1, d)
    compositions: tuple[np.ndarray, ...]
    images: np.ndarray | None  # (k + 1, S, S, 3) uint8 when asked for


@dataclass(frozen=True)
class PlanResult:
    """The output set P* of one query and what the ensemble lacked while answering it."""

    plans: list[Plan]
    answered: list[str]
    missing: list[str]
    excluded: list[str]
    failed: dict[str, str]
    timings_ms: dict[str, float]
    query_id: str

    @classmethod
    def from_reply(cls, r: PlanReply) -> PlanResult:
        plans = [
            Plan(
                p.member,
                p.index,
                p.score,
                p.plan.nodes,
                p.plan.actions,
                p.plan.latents,
                p.plan.compositions,
                p.plan.images,
            )
            for p in r.plans
        ]
        return cls(plans, r.answered, r.missing, r.excluded, r.failed, r.timings_ms, r.query_id)


class Client:
    """A context-managed Zenoh session that asks the aggregator of one ensemble."""

    def __init__(
        self,
        connect: str | list[str] = "tcp/127.0.0.1:7447",
        *,
        ensemble: str = wire.DEFAULT_ENSEMBLE,
        config_file: str | None = None,
    ) -> None:
        import zenoh

        self._z = zenoh
        self.ensemble = wire.check_name(ensemble, "ensemble")
        endpoints = [connect] if isinstance(connect, str) else list(connect)
        cfg = wire.zenoh_config("client", connect=endpoints, config_file=config_file)
        where = ", ".join(endpoints) or config_file
        what = f"cannot reach a Zenoh router at {where}"
        self.session = wire.open_session(cfg, what, Code.NO_AGGREGATOR)

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.session.close()

    def plan(
        self,
        start: np.ndarray,
        goal: np.ndarray,
        *,
        deadline: float = wire.DEFAULT_DEADLINE_MS / 1e3,
        max_plans: int = wire.DEFAULT_MAX_PLANS,
        images: bool = True,
        min_members: int = 1,
        method: str = "ensemble",
    ) -> PlanResult:
        """Plans from ``start`` to ``goal`` (uint8 (S, S, 3) images), answered within about
        ``deadline`` seconds; raises RemoteError with a code otherwise."""
        req = PlanRequest(
            np.asarray(start),
            np.asarray(goal),
            int(deadline * 1e3),
            max_plans,
            images,
            min_members,
            method,
            uuid.uuid4().hex[:16],
        )
        return PlanResult.from_reply(PlanReply.decode(self.request(req.encode(), deadline)))

    def request(self, payload: bytes, deadline: float) -> bytes:
        """Send raw request bytes to the ensemble's plan key; the raw reply, or RemoteError.

        Public so tests and tools can send malformed requests on purpose.
        """
        key = wire.plan_key(self.ensemble)
        errors: list[RemoteError] = []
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
        real = [e for e in errors if e.code != Code.UNKNOWN_ENSEMBLE]
        if real:
            if real[0].message.startswith("transport error"):
                raise RemoteError(
                    Code.DEADLINE,
                    f"no answer from the aggregator of {self.ensemble!r} within "
                    f"{deadline + GRACE_S:.1f} s",
                )
            raise real[0]
        if errors:
            raise errors[0]
        raise RemoteError(
            Code.NO_AGGREGATOR,
            f"no aggregator answers on {key}; start one with `enslsr aggregator --ensemble "
            f"{self.ensemble}` connected to the same router",
        )

    def status(self, timeout: float = 2.0) -> dict:
        """The aggregator's roster and counters (``members``: list of MemberInfo)."""
        for r in self.session.get(wire.status_key(self.ensemble), timeout=timeout):
            if r.ok is not None:
                return wire.decode_status(r.ok.payload.to_bytes())
        raise RemoteError(Code.NO_AGGREGATOR, f"no aggregator answers on ensemble {self.ensemble}")
