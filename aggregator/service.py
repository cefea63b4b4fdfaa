"""The aggregator process: tracks live members, fans each query out, selects, answers.

Members are learnt from liveliness tokens (with history, so an aggregator started late
sees everyone). A client query is answered by: validate, fan the request out to every
member of the ensemble with one get (target ALL, no consolidation, timeout = what is left
of the deadline), gather until every member expected at the start has answered, failed or
left, or the deadline passes, then :func:`aggregator.ensemble.select_plans` (the function
the experiments use), reply with the plans, who answered and who was missing, and publish
the same reply on the result key. A bounded work queue and a pool of threads keep many
queries in flight; Zenoh callbacks only put into Python queues.

:class:`Roster` and :func:`combine` are pure and tested without Zenoh.
"""

from __future__ import annotations

import dataclasses
import logging
import queue
import threading
import time
from collections import Counter
from dataclasses import dataclass, field

from enslsr import wire
from enslsr.aggregator.ensemble import choose
from enslsr.defaults import DEFAULT_ENDPOINT, DEFAULT_ENSEMBLE, LEASE_MS
from enslsr.errors import Code, ConfigError, RemoteError, WireError, check_int
from enslsr.runtime.logs import Tally
from enslsr.runtime.signals import StopSignal
from enslsr.runtime.transport import (
    limit_heap_growth,
    log_router_links,
    open_session,
    token_held,
    zenoh_config,
)
from enslsr.wire import MemberInfo, MemberReply, PlanReply, PlanRequest

log = logging.getLogger("enslsr.aggregator")
RESERVE_MS = 30  # of each deadline kept for selection and the reply
INFO_WAIT_S = 2.0  # at start, how long to wait for the info of the members already live


@dataclass
class AggregatorConfig:
    """Settings of the aggregator process; every value has a default."""

    ensemble: str = DEFAULT_ENSEMBLE
    connect: list[str] = field(default_factory=lambda: [DEFAULT_ENDPOINT])
    config_file: str | None = None
    fingerprint: str | None = None  # default: decided by the live members (Roster)
    workers: int = 8  # queries handled at once
    queue_size: int = 64  # queries waiting before OVERLOADED
    lease_ms: int = LEASE_MS

    def __post_init__(self) -> None:
        try:
            wire.check_name(self.ensemble, "ensemble")
        except WireError as e:
            raise ConfigError(e.message, "ensemble") from None
        fp = self.fingerprint
        if fp is not None and not (
            isinstance(fp, str) and len(fp) == 32 and all(c in "0123456789abcdef" for c in fp)
        ):
            raise ConfigError(
                f"fingerprint must be a dataset fingerprint (32 lowercase hex digits, as "
                f"`enslsr data` prints), got {fp!r}",
                "fingerprint",
            )
        for name in ("workers", "queue_size"):
            check_int(name, getattr(self, name), 1)
        if self.lease_ms < 100:
            raise ConfigError(f"lease_ms must be >= 100, got {self.lease_ms}", "lease_ms")


class Roster:
    """The live members and what they said about themselves (thread-safe).

    The ensemble's dataset fingerprint is the configured one (``deploy up`` pins it from
    the S-LSR files); without one it is decided by the live members: the fingerprint that
    most live members with known info share, decided again whenever a member joins, leaves
    or tells its info (a tie keeps the current choice, else takes the smallest
    fingerprint; no live member with known info: undecided). So one member built on other
    data can never lock the ensemble out, and a fingerprint leaves with its last member.
    Members built on other data are live but excluded from every query.
    """

    def __init__(self, fingerprint: str | None = None) -> None:
        self._lock = threading.Lock()
        self._live: dict[str, MemberInfo | None] = {}
        self._pinned = fingerprint
        self._decided: str | None = fingerprint
        self.version = 0  # bumped on every change, so waiters can notice

    def _decide(self) -> None:  # with the lock held
        if self._pinned is not None:
            return
        counts = Counter(i.dataset_fingerprint for i in self._live.values() if i is not None)
        if not counts:
            self._decided = None
            return
        top = max(counts.values())
        best = sorted(fp for fp, n in counts.items() if n == top)
        if self._decided not in best:
            if self._decided is not None:
                log.warning("ensemble fingerprint now %s (was %s)", best[0], self._decided)
            self._decided = best[0]

    def join(self, member: str) -> None:
        with self._lock:
            self._live.setdefault(member, None)
            self.version += 1

    def leave(self, member: str) -> None:
        with self._lock:
            self._live.pop(member, None)
            self._decide()
            self.version += 1

    def set_info(self, info: MemberInfo) -> None:
        """Record a live member's info (that of a member not live is ignored)."""
        with self._lock:
            if info.member in self._live:
                self._live[info.member] = info
                self._decide()

    def has_info(self, member: str) -> bool:
        with self._lock:
            return self._live.get(member) is not None

    @property
    def fingerprint(self) -> str | None:
        with self._lock:
            return self._decided

    @property
    def pinned(self) -> bool:
        return self._pinned is not None

    def live(self) -> list[str]:
        with self._lock:
            return sorted(self._live)

    def infos(self) -> list[MemberInfo]:
        with self._lock:
            return [i for _, i in sorted(self._live.items()) if i is not None]

    def matches(self, info: MemberInfo) -> bool:
        fp = self.fingerprint
        return fp is None or info.dataset_fingerprint == fp

    def split(self) -> tuple[list[str], list[str]]:
        """(expected, excluded): live members of the ensemble's data (or not yet known)
        and live members built on other data."""
        with self._lock:
            fp = self._decided
            items = sorted(self._live.items())
        bad = [m for m, i in items if i and fp and i.dataset_fingerprint != fp]
        return [m for m, _ in items if m not in bad], bad

    def image_size(self) -> int | None:
        sizes = {i.image_size for i in self.infos() if self.matches(i)}
        return sizes.pop() if len(sizes) == 1 else None


def combine(
    req: PlanRequest,
    ensemble: str,
    expected: list[str],
    replies: dict[str, MemberReply],
    failed: dict[str, RemoteError],
    excluded: list[str],
    left: frozenset[str] = frozenset(),
) -> PlanReply:
    """The reply to one query from what the members sent; raises RemoteError when there is
    nothing to select from (no members, all left, quorum not met, every member failed).
    ``left``: expected members whose liveliness ended during the query."""
    if not replies and not failed and set(expected) <= left:
        why = f" ({len(excluded)} live members of other data excluded)" if excluded else ""
        gone = " (all left during the query)" if expected else ""
        raise RemoteError(Code.NO_MEMBERS, f"no members in ensemble {ensemble}{why}{gone}")
    order = sorted(replies)
    if len(order) < max(req.min_members, 1):
        if not order and failed:
            codes = {e.code for e in failed.values()}
            code = codes.pop() if len(codes) == 1 else Code.INTERNAL
            first = next(iter(failed.values()))
            raise RemoteError(code, f"every member failed, e.g. {first.member}: {first.message}")
        code = Code.DEADLINE if not order else Code.QUORUM
        missing = sorted(set(expected) - set(order) - set(failed))
        raise RemoteError(
            code,
            f"{len(order)} of {len(expected)} members answered within {req.deadline_ms} ms "
            f"(min_members {req.min_members}); missing: {', '.join(missing) or 'none'}",
        )
    try:
        chosen = choose(
            order,
            [replies[m].plans for m in order],
            method=req.method,
            avoid_first=req.avoid_first,
        )
    except ConfigError as e:  # avoid_first of another width than the members' actions
        raise RemoteError(Code.BAD_MESSAGE, str(e)) from e
    return PlanReply(
        ensemble=ensemble,
        method=req.method,
        plans=chosen.plans,
        answered=order,
        missing=sorted(set(expected) - set(order) - set(failed)),
        excluded=sorted(excluded),
        failed={m: f"{e.code}: {e.message}" for m, e in sorted(failed.items())},
        query_id=req.query_id,
        agreement=chosen.agreement,
    )


def process_plan_max(replies) -> float:
    """The most planning time one worker process spent on a query: a process hosting
    several members plans them one after another, so its members' plan times add up
    (members told apart by the host and pid of their info)."""
    spent: dict[tuple[str, int], float] = {}
    for r in replies:
        where = (r.info.host, r.info.pid) if r.info.pid else (r.info.member, 0)
        spent[where] = spent.get(where, 0.0) + r.plan_ms
    return max(spent.values(), default=0.0)


_DONE = object()
COUNTERS = (
    "queries",  # plan queries taken up
    "answered",  # ... answered with a plan_reply
    "errors",  # ... answered with an error
    "overloaded",  # plan queries refused with OVERLOADED (the work queue was full)
    "fanouts",  # gets sent to the members
    "member_overloaded",  # OVERLOADED error replies received from members
    "dropped_replies",  # member replies dropped: bad key, no token, info of another member
    "published",  # replies published on the result key (only while someone subscribes)
)


class Aggregator:
    """The running service on an open session (see :func:`serve`)."""

    def __init__(self, session, cfg: AggregatorConfig, stop: StopSignal | None = None) -> None:
        """``stop`` is set when this aggregator must stop serving: another one of the
        ensemble started in the same instant and has the lower session id
        (:attr:`superseded` names it)."""
        import zenoh

        self.z, self.session, self.cfg = zenoh, session, cfg
        self.ens = cfg.ensemble
        self.roster = Roster(cfg.fingerprint)
        self.counters = dict.fromkeys(COUNTERS, 0)
        self._lock = threading.Lock()
        self._overloaded = Tally("answered OVERLOADED (work queue full)", log)
        self._member_overloaded = Tally("members answered OVERLOADED", log)
        self.work: queue.Queue = queue.Queue(cfg.queue_size)
        self.info_todo: queue.Queue = queue.Queue()
        # Callbacks, not channels drained by threads of our own: an idle thread iterating a
        # channel wakes to poll and competes for the interpreter with the threads that
        # select; these callbacks only update the roster, queue a query or answer at once.
        cb = zenoh.handlers.Callback
        self._refuse_if_served()
        # Two aggregators started in the same instant both pass that look. Each holds a
        # claim from here on and follows the others' claims: of two, the one with the
        # higher session id stops (before or soon after it starts to answer).
        self.zid, self.superseded, self._stop = str(session.zid()), None, stop
        self.claim = session.liveliness().declare_token(
            wire.aggregator_claim_key(self.ens, self.zid)
        )
        self.threads = [threading.Thread(target=self._info_loop, daemon=True)]
        for t in self.threads:
            t.start()
        # the members live now, asked before the history subscriber is declared: in Zenoh
        # 1.10 a liveliness get issued after such a subscriber in the same session returns
        # no token at all
        live_now = self._live_members()
        self.claim_sub = session.liveliness().declare_subscriber(
            wire.aggregator_claim_pattern(self.ens), cb(self._on_claim), history=True
        )
        self.live_sub = session.liveliness().declare_subscriber(
            wire.member_token_pattern(self.ens), cb(self._on_token), history=True
        )
        self._await_infos(live_now, INFO_WAIT_S)
        self.plan_q = session.declare_queryable(wire.PLAN_KEY_ANY, cb(self._on_query))
        self.status_q = session.declare_queryable(wire.status_key(self.ens), cb(self._on_status))
        self.result_pub = session.declare_publisher(
            wire.result_key(self.ens), congestion_control=zenoh.CongestionControl.BLOCK
        )
        # publish only while a subscriber matches: serialising and routing a reply nobody
        # reads is pure cost; the listener keeps the flag current (a plain bool, set in
        # Zenoh's thread, read in ours)
        self._result_matched = bool(self.result_pub.matching_status.matching)
        self._result_listener = self.result_pub.declare_matching_listener(self._on_matching)
        more = [threading.Thread(target=self._work_loop, daemon=True) for _ in range(cfg.workers)]
        for t in more:
            t.start()
        self.threads += more
        self.token = session.liveliness().declare_token(wire.aggregator_token_key(self.ens))

    def _count(self, key: str) -> None:
        with self._lock:
            self.counters[key] += 1

    def _drop(self, key_expr, why: str) -> None:
        """A member reply that is not taken: counted and logged, one line per reply."""
        self._count("dropped_replies")
        log.warning("reply on %s dropped: %s", key_expr, why)

    # -- roster ------------------------------------------------------------------------------
    def _refuse_if_served(self) -> None:
        """Refuse to start while another aggregator serves this ensemble, or is starting
        (holds a claim): clients would get two answers and take whichever came first. A
        predecessor that died without closing its session is waited for until its lease
        ends."""
        wait_s = self.cfg.lease_ms / 1000 + 1.0
        keys = (wire.aggregator_token_key(self.ens), wire.aggregator_claim_pattern(self.ens))
        if any(token_held(self.session, key, wait_s=wait_s) for key in keys):
            raise ConfigError(
                f"another aggregator already serves ensemble {self.ens}; stop it first, "
                "or give this one another --ensemble",
                "ensemble",
            )

    def _on_claim(self, sample) -> None:
        zid = wire.key_chunk(str(sample.key_expr), 4)
        if sample.kind != self.z.SampleKind.PUT or zid >= self.zid or self.superseded:
            return  # a claim gone, ours, or one that will stop for ours
        self.superseded = zid
        log.error(
            "another aggregator of ensemble %s (session %s) serves it too (started in the "
            "same instant, or while this one was suspended; this one is session %s); the "
            "lower session id serves, so this one stops",
            self.ens,
            zid,
            self.zid,
        )
        if self._stop is not None:
            self._stop.set()

    def _live_members(self) -> set[str]:
        """The members whose liveliness token exists now."""
        return {
            wire.member_of_token(str(r.ok.key_expr))
            for r in self.session.liveliness().get(
                wire.member_token_pattern(self.ens), timeout=INFO_WAIT_S
            )
            if r.ok is not None
        }

    def _await_infos(self, members: set[str], wait_s: float) -> None:
        """Before taking queries: wait (up to ``wait_s``) until the info of every member
        live at start is known, so the first query already sees the ensemble's data."""
        t_end = time.monotonic() + wait_s
        while not all(self.roster.has_info(m) for m in members) and time.monotonic() < t_end:
            time.sleep(0.01)
        known = sum(self.roster.has_info(m) for m in members)
        log.info(
            "%d members live at start (%d with info), fingerprint %s",
            len(members),
            known,
            self.roster.fingerprint,
        )

    def _on_token(self, sample) -> None:
        member = wire.member_of_token(str(sample.key_expr))
        if sample.kind == self.z.SampleKind.PUT:
            log.info("member %s joined", member)
            self.roster.join(member)
            self.info_todo.put(member)
        else:
            log.info("member %s left", member)
            self.roster.leave(member)

    def _info_loop(self) -> None:
        """Ask each member that joins for its info without waiting for the answer (a hung
        member delays nobody else's); the answers come back through the same queue."""
        while (item := self.info_todo.get()) is not None:
            if isinstance(item, str):
                self._ask_info(item)
                continue
            member, r = item
            if r.ok is None:
                continue
            key = str(r.ok.key_expr)
            if key != wire.member_info_key(self.ens, member):
                self._drop(key, f"not the info key of member {member}")
                continue
            try:
                info = MemberInfo.decode(r.ok.payload.to_bytes())
            except WireError as e:
                self._drop(key, f"bad member_info: {e.message}")
                continue
            if info.member != member:
                self._drop(key, f"member_info names {info.member!r}, not {member!r}")
                continue
            self.roster.set_info(info)

    def _ask_info(self, member: str) -> None:
        put = self.info_todo.put
        try:
            self.session.get(
                wire.member_info_key(self.ens, member),
                self.z.handlers.Callback(lambda r: put((member, r))),
                timeout=2.0,
            )
        except Exception as e:  # an info failure only delays exclusion checks
            log.warning("no info from member %s: %s", member, e)

    # -- client queries ----------------------------------------------------------------------
    def _on_query(self, query) -> None:
        ens = wire.ensemble_of(str(query.key_expr))
        if ens != self.ens:  # cheap and routine where ensembles share routers: debug only
            log.debug("query for ensemble %r refused", ens)
            with query:
                msg = f"no ensemble {ens!r} here; this aggregator serves {self.ens!r}"
                query.reply_err(wire.error_reply(Code.UNKNOWN_ENSEMBLE, msg))
            return
        try:
            self.work.put_nowait((query, time.perf_counter()))
        except queue.Full:
            self._count("overloaded")
            msg = f"{self.work.maxsize} queries already waiting; retry later"
            self._overloaded.hit(msg)
            with query:
                query.reply_err(wire.error_reply(Code.OVERLOADED, msg))

    def status(self) -> wire.Status:
        """The status reply: roster, fingerprint (``""`` while undecided), excluded members
        and counters."""
        with self._lock:
            counters = dict(self.counters, live=len(self.roster.live()))
        _, excluded = self.roster.split()
        fp = self.roster.fingerprint or ""
        return wire.Status(self.ens, self.roster.infos(), counters, excluded, fp)

    def _on_status(self, query) -> None:
        with query:
            query.reply(str(query.key_expr), self.status().encode())

    def _work_loop(self) -> None:
        while (item := self.work.get()) is not None:
            self._serve(*item)
            item = None  # an idle thread holds no query (nor its payload)

    def _serve(self, query, t_in: float) -> None:
        """Answer one client query. Everything it holds (payload, reply) is local, so it is
        freed when the answer is sent, not when this thread takes up its next query."""
        with query:
            self._count("queries")
            payload = query.payload.to_bytes() if query.payload is not None else b""
            try:
                reply = self.handle(payload, t_in)
                body = reply.encode()
            except (WireError, RemoteError) as e:
                self._count("errors")
                log.warning("query refused: %s %s", e.code, e.message)
                qid = wire.request_query_id(payload)
                query.reply_err(wire.error_reply(e.code, e.message, qid))
                return
            except Exception as e:
                self._count("errors")
                log.exception("query failed")
                msg, qid = f"{type(e).__name__}: {e}", wire.request_query_id(payload)
                query.reply_err(wire.error_reply(Code.INTERNAL, msg, qid))
                return
            del payload
            query.reply(str(query.key_expr), body, express=True)
            self._count("answered")
        if self._result_matched:
            self.result_pub.put(body)
            self._count("published")

    def _on_matching(self, status) -> None:
        self._result_matched = bool(status.matching)

    def handle(self, payload: bytes, t_in: float) -> PlanReply:
        """Answer one plan request (raises WireError / RemoteError for error replies)."""
        req = PlanRequest.decode(payload)
        expected, excluded = self.roster.split()
        if not expected:
            return combine(req, self.ens, [], {}, {}, excluded)  # raises NO_MEMBERS
        side = self.roster.image_size()
        wire.check_image(req.start, "start", side)
        wire.check_image(req.goal, "goal", side)
        deadline = t_in + req.deadline_ms / 1e3
        t_out = time.perf_counter()
        budget_ms = (deadline - t_out) * 1e3 - RESERVE_MS
        if budget_ms < 1:
            raise RemoteError(Code.DEADLINE, f"deadline {req.deadline_ms} ms passed in the queue")
        fwd = dataclasses.replace(req, deadline_ms=int(budget_ms))
        replies, failed, left = self._gather(fwd, expected, deadline - RESERVE_MS / 1e3)
        t_sel = time.perf_counter()
        # the fingerprint is decided again with what the replies said (each carries its
        # member's info): members of other data are excluded only now, by the final choice
        strangers = {m for m, r in replies.items() if not self.roster.matches(r.info)}
        replies = {m: r for m, r in replies.items() if m not in strangers}
        _, excluded_now = self.roster.split()
        excluded = sorted((set(excluded_now) | strangers) - set(replies))
        expected = [m for m in expected if m not in excluded]
        failed = {m: e for m, e in failed.items() if m not in excluded}
        out = combine(req, self.ens, expected, replies, failed, excluded, left)
        t_end = time.perf_counter()
        out.timings_ms = {
            "queue": round((t_out - t_in) * 1e3, 3),
            "fanout": round((t_sel - t_out) * 1e3, 3),
            "select": round((t_end - t_sel) * 1e3, 3),
            "total": round((t_end - t_in) * 1e3, 3),
            "member_plan_max": round(max((r.plan_ms for r in replies.values()), default=0), 3),
            "member_plan_cpu_max": round(
                max((r.plan_cpu_ms for r in replies.values()), default=0), 3
            ),
            "process_plan_max": round(process_plan_max(replies.values()), 3),
            "member_wait_max": round(max((r.wait_ms for r in replies.values()), default=0), 3),
        }
        return out

    def _gather(
        self, fwd: PlanRequest, expected: list[str], until: float
    ) -> tuple[dict[str, MemberReply], dict[str, RemoteError], frozenset[str]]:
        """Fan out and collect until every expected member answered, failed or left, the
        get ended, or ``until`` passed. The replies are every live member's, whatever its
        data (the caller sorts them by fingerprint); a reply is taken only on a live
        member's own plan key, and carrying that member's info."""
        inbox: queue.Queue = queue.Queue()
        handler = self.z.handlers.Callback(inbox.put, lambda: inbox.put(_DONE))
        self.session.get(
            wire.member_plan_fanout(self.ens),
            handler,
            payload=fwd.encode(),
            target=self.z.QueryTarget.ALL,
            consolidation=self.z.ConsolidationMode.NONE,
            express=True,
            timeout=max(until - time.perf_counter(), 0.001),
        )
        self._count("fanouts")  # the request is on its way to every member
        replies: dict[str, MemberReply] = {}
        failed: dict[str, RemoteError] = {}
        waiting = set(expected)
        version = self.roster.version
        quorum, grace = fwd.quorum, fwd.grace_ms / 1e3
        while waiting and (remain := until - time.perf_counter()) > 0:
            try:
                r = inbox.get(timeout=min(remain, 0.02))
            except queue.Empty:
                r = None
            if version != self.roster.version:  # a member that left is not waited for
                version = self.roster.version
                waiting &= set(self.roster.live())
            if r is None:
                continue
            if r is _DONE:  # the get ended: unanswered members' sessions are gone
                self._await_departures(waiting, min(until, time.perf_counter() + 0.5))
                break
            if r.ok is not None:
                self._take_reply(r.ok, replies, failed, waiting)
                if quorum and len(replies) == quorum:  # the rest get the grace time only
                    until = min(until, time.perf_counter() + grace)
            else:
                self._take_error(r.err, replies, failed, waiting)
            r = None
        live = set(self.roster.live())
        return replies, failed, frozenset(m for m in expected if m not in live)

    def _take_reply(self, sample, replies, failed, waiting) -> None:
        key = str(sample.key_expr)
        member = wire.member_of_reply(key, self.ens)
        if member is None:
            return self._drop(key, "not a member's plan key")
        if member not in self.roster.live():
            return self._drop(key, f"member {member} holds no liveliness token")
        if member in replies or member in failed:
            return self._drop(key, f"member {member} already answered this query")
        try:
            mr = MemberReply.decode(sample.payload.to_bytes())
        except WireError as e:
            log.warning("bad reply from member %s: %s", member, e.message)
            failed[member] = RemoteError(e.code, f"bad reply: {e.message}", member)
            waiting.discard(member)
            return None
        if mr.info.member != member:
            return self._drop(key, f"its info names member {mr.info.member!r}")
        self.roster.set_info(mr.info)
        replies[member] = mr
        waiting.discard(member)
        return None

    def _take_error(self, err, replies, failed, waiting) -> None:
        e = wire.decode_error(err.payload.to_bytes())
        if not isinstance(e, RemoteError) or not e.member:
            return  # Zenoh's own (e.g. the get's timeout): the members stay missing
        if e.member not in self.roster.live() or e.member in replies or e.member in failed:
            self._drop("(error reply)", f"member {e.member!r} is not live or already answered")
            return
        if e.code == Code.OVERLOADED:
            self._count("member_overloaded")
            self._member_overloaded.hit(f"{e.member}: {e.message}")
        failed[e.member] = e
        waiting.discard(e.member)

    def _await_departures(self, members: set[str], until: float) -> None:
        """Give liveliness a moment to report members whose get ended without a reply
        (killed mid-query), so the reply can say they left rather than timed out."""
        while members & set(self.roster.live()) and time.perf_counter() < until:
            time.sleep(0.005)

    def close(self) -> None:
        self.token.undeclare()
        for q in (self.plan_q, self.status_q, self.live_sub, self._result_listener):
            q.undeclare()
        self.claim_sub.undeclare(), self.claim.undeclare()
        self.info_todo.put(None)  # the threads end once what is queued is done
        for _ in range(self.cfg.workers):
            self.work.put(None)
        for t in self.threads:
            t.join(timeout=5)


def serve(cfg: AggregatorConfig, stop: StopSignal) -> int:
    """Run the aggregator until ``stop`` is set."""
    from enslsr.runtime.threads import blas_threads, single_thread_blas

    single_thread_blas()  # selection runs on many query threads; spinning BLAS threads steal CPU
    log.info("BLAS threads: %s", blas_threads())
    limit_heap_growth()  # large requests and replies must not fragment the thread heaps
    zcfg = zenoh_config(
        "client", connect=cfg.connect, config_file=cfg.config_file, lease_ms=cfg.lease_ms
    )
    with open_session(zcfg, f"aggregator cannot reach {cfg.connect}") as session:
        links = log_router_links(session, log)  # noqa: F841 (kept while it serves)
        agg = Aggregator(session, cfg, stop)
        if not agg.superseded:
            print(f"aggregator ready: ensemble={cfg.ensemble}", flush=True)
        stop.wait()
        agg.close()
        log.info("stopped: %s", agg.counters)
    if agg.superseded:
        raise ConfigError(
            f"another aggregator of ensemble {cfg.ensemble} (session {agg.superseded}) "
            "serves it too, started in the same instant or while this one was suspended; "
            "this one stopped",
            "ensemble",
        )
    return 0


def main(cfg: AggregatorConfig) -> int:
    with StopSignal() as stop:
        return serve(cfg, stop)
