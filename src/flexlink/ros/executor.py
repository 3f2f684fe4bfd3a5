"""A lean single-threaded executor for flexlink's processes: one persistent wait set, direct dispatch.

Why: rclpy's SingleThreadedExecutor rebuilds a wait set over every entity of every node on each wake (six
parameter services per node, QoS event handlers, guard conditions) and wraps each callback in a Task; with
four node processes on two cores that alone kept the graph below real time at 1 kHz (issue 8, measured with
trivial nodes: 950 lockstep steps/s, 6 % of realtime deadlines met). This executor

- builds one ``_rclpy.WaitSet`` sized for the nodes' entities, with their handles held (so no entity can be
  destroyed while it is in the wait set), and rebuilds it only when the entity set changes: rclpy calls
  :meth:`wake` whenever a node creates or destroys an entity, and :meth:`add_node` / :meth:`remove_node` do;
- on each wake re-adds the held handles (rcl_wait clears the slots that were not ready), waits, and calls the
  callbacks of what is ready directly: timers, subscriptions (typed and raw), services, clients, guard
  conditions and waitables; coroutine callbacks and futures' done callbacks run as Tasks, as in rclpy;
- while periodic ticks (:meth:`LeanExecutor.every`, the realtime plant) sleep to their deadlines, lets a
  thread of its own (:class:`~flexlink.ros.wait_thread.WaitThread`) block in rcl_wait and sleeps on a
  condition variable: an rcl_wait costs about 100 us of CPU on Fast DDS whatever it waits for, a timed wait
  on a lock what a sleep does (the realtime container: 500 -> 425 ms of CPU per second at 1 kHz, alternated
  runs in a slow hour). So does an executor once another thread has published to one of its local
  subscriptions (the bridge's loop thread, in the rig container): that publish pokes the condition
  (:meth:`~flexlink.ros.wait_thread.WaitThread.poke`) instead of triggering the guard condition, whose wake
  is an rcl_wait's return (the rig container's executor thread: 187 -> 144 ms of CPU per second, medians of
  3 alternated runs in a slow hour). A process woken by DDS waits in rcl_wait itself: a wait thread would
  add a thread switch to each of its wakes (the virtual rig's control container, then a process of its
  own, answered fewer samples with it);
- polls the QoS event handlers (incompatible QoS or type, matched, deadline...: two or more per publisher
  and subscription, 30 in the control container) in a second wait set every ``EVENT_POLL`` s instead of
  waiting on them: they are reports, and re-adding them on every wake cost more than the control callbacks
  (measured: about 70 us of each wake in the container, three wakes per sample);
- lets a callback's exception end the spin, wrapped in :class:`CallbackError`, which names the node (a
  container of several nodes says which one failed) and chains the original traceback;
- never waits longer than ``max_wait`` s, so Python's signal handlers (run only between bytecodes) take
  effect within that time;
- delivers only the newest queued message of a subscription marked with :func:`newest_only` (the control
  nodes' inputs), counting the ones it skips in ``skipped`` and per subscription (:func:`superseded`, what
  a node's run summary reports: a flood of hostile messages is mostly superseded, not refused): a node
  that fell behind (a stopped or starved process) otherwise answered its backlog one sample per wake, and
  on a loaded machine never caught up, so its commands stayed several periods late, beyond the loop's
  delay margin (the fault campaign, issue 10: a controller SIGSTOPped for 50 ms left the realtime arm
  oscillating).

- while periodic ticks run, serves a service request (a parameter set: 0.2 ms of CPU in a slow hour) only
  when the next deadline is at least ``SERVICE_SLACK`` of a period away, i.e. after the tick's chain of
  callbacks: a request taken later waits in a queue of its own until then, so it never delays a tick (200
  parameter sets a second cost a realtime run 0.0002-0.0032 of its deadlines in the fault campaign's storm,
  0-0.0001 with it).

Callback groups are not consulted: one thread runs every callback, so nothing runs concurrently anyway.

It relies on rclpy internals (``_rclpy.WaitSet``, the entity handles, ``Subscription._callback_type``,
``Client.get_pending_request``, ``Waitable.add_to_wait_set``), as of rclpy 7.1.6 (Jazzy), pinned in
requirements/runtime.txt; tests/nodes/test_executor.py pins the behaviour relied on. This module and its wait
thread (flexlink.ros.wait_thread) are the only ones that touch them.
"""

from __future__ import annotations

import inspect
import threading
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from typing import Any

from rclpy.context import Context
from rclpy.event_handler import EventHandler
from rclpy.exceptions import InvalidHandle
from rclpy.executors import (
    ConditionReachedException,
    Executor,
    ExternalShutdownException,
    ShutdownException,
    TimeoutObject,
)
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription
from rclpy.task import Future, Task

from flexlink.errors import FlexlinkError
from flexlink.ros.intra import IntraProcess, LocalSubscription
from flexlink.ros.wait_thread import WaitThread

RCLPY_VERSION = "7.1.6"  # the rclpy whose internals this module uses (tests check the installed one)
MAX_WAIT = 0.05  # s: the longest one wait lasts, so a signal is handled within about this time
EVENT_POLL = 0.1  # s between polls of the QoS event handlers
# s: the longest a chain of local deliveries runs before the wait set is polled (timers, services, DDS),
# when no wait thread waits on it; a lockstep container's chain never ends by itself
DDS_POLL = 0.001
DISARM_POLL = 0.01  # s between wakes of the wait thread while taking the wait set back
LOCAL_BATCH = 64  # local deliveries run per spin_once between two checks for DDS work
SERVICE_SLACK = 0.5  # of a period: a service runs only with at least this long left to the next deadline


def newest_only(subscription: Subscription) -> Subscription:
    """Mark ``subscription`` so that :class:`LeanExecutor` hands its callback only the newest queued message
    (the skipped ones are counted on the executor). Mark it as it is created: the executor reads the mark
    when it builds its wait set (creating the subscription makes it rebuild). Other executors ignore it."""
    subscription._flexlink_newest = True  # type: ignore[attr-defined]
    subscription._flexlink_superseded = 0  # type: ignore[attr-defined]
    return subscription


def one_source(subscription: Subscription, refuse: Callable[[str], None]) -> Subscription:
    """Mark ``subscription``, a loop input, so that while a publisher of its :class:`LeanExecutor` feeds it
    it takes no message from outside the process: each is passed to ``refuse(reason)`` instead of the
    callback (flexlink.ros.intra, One source). Mark it as it is created, as :func:`newest_only`."""
    subscription._flexlink_one_source = refuse  # type: ignore[attr-defined]
    return subscription


def sole_source(subscription: Subscription) -> bool:
    """Whether a :func:`one_source` subscription's messages all come from a publisher of its own process (as
    of the executor's last look at its nodes)."""
    return getattr(subscription, "_flexlink_sole", False)


def superseded(subscription: Subscription) -> int:
    """Messages of a :func:`newest_only` subscription replaced by a newer one before its callback ran."""
    return getattr(subscription, "_flexlink_superseded", 0)


@dataclass(eq=False)
class Periodic:
    """``tick(k, periods)`` at ``start + k period`` (monotonic clock) on the executor's thread, as
    flexlink.rt.PeriodicLoop runs it on a thread of its own (``periods`` > 1 after a late tick: the
    deadlines missed are skipped, not queued; ``tick`` returning False ends it). See
    :meth:`LeanExecutor.every`."""

    period: float
    tick: Any
    node: Node | None
    start_time: float
    k: int = 0  # the last deadline ticked
    overruns: int = 0
    done: bool = False

    def next_deadline(self) -> float:
        return self.start_time + (self.k + 1) * self.period

    def stop(self) -> None:
        self.done = True


class CallbackError(FlexlinkError):
    """A node's callback raised: the spin ends; ``node`` names it, ``__cause__`` is the exception."""

    def __init__(self, node: str, entity: str, exc: BaseException) -> None:
        super().__init__(f"node {node!r} failed in a {entity} callback: {type(exc).__name__}: {exc}")
        self.node = node


@dataclass
class _WaitSet:
    """The persistent wait set and what its ready pointers dispatch to."""

    handle: Any
    stack: ExitStack
    events: Any  # the second wait set, of the QoS event handlers (None without any)
    adds: list = field(default_factory=list)  # (bound add method, handle) re-added on each wake
    waitables: list = field(default_factory=list)  # (waitable, node) waited on
    event_handlers: list = field(default_factory=list)  # (event handler, node) polled
    # pointer -> (subscription, node, newest_only, its LocalSubscription or None)
    subscriptions: dict = field(default_factory=dict)
    timers: dict = field(default_factory=dict)
    services: dict = field(default_factory=dict)
    clients: dict = field(default_factory=dict)
    guards: dict = field(default_factory=dict)  # pointer -> (guard condition, node or None)


class LeanExecutor(Executor):
    """Single-threaded executor with a persistent wait set (see the module docstring)."""

    def __init__(self, *, context: Context | None = None, max_wait: float = MAX_WAIT,
                 intra_process: bool = True, audit: bool = False) -> None:
        super().__init__(context=context)
        self.max_wait = max_wait
        # the nodes' local deliveries (flexlink.ros.intra); None: every message over DDS, as rclpy does
        self.intra = IntraProcess(self._wake_local, audit=audit) if intra_process else None
        self._dirty = True
        self._ws: _WaitSet | None = None
        self._waiter = WaitThread()  # waits while periodic ticks sleep to their deadlines (see _spin_once)
        self._next_poll = 0.0
        self._next_event_poll = 0.0
        self._own_waits = 0  # rcl_waits on this executor's thread
        # held while a thread spins: shutdown() from another thread destroys the guard conditions and
        # releases the handles only after the spin has left _spin_once (releasing them under it let rcl wait
        # on destroyed entities; destroying the guards under a rebuild left it adding None). Reentrant: a
        # callback may shut its own executor down.
        self._spin_lock = threading.RLock()
        self._periodic: list[Periodic] = []
        # called before each wait that can block: work that must not delay a sample's chain of callbacks
        # (the sample tap's writes: 7 topics x 16 records in one go cost a realtime sample its deadline)
        self.on_idle: list = []
        self.rebuilds = 0  # how often the wait set was built (tests check it is not per wake)
        self._skipped = 0  # taken from DDS by a newest_only subscription and never handed to its callback
        self._requests: list[tuple] = []  # (service, node, request, header) taken, waiting for slack
        self.deferred = 0  # service requests that waited for slack (tests check that they do)

    @property
    def rcl_waits(self) -> int:
        """rcl_waits done so far, on the wait thread and on this executor's: one per DDS wake, none per
        periodic tick or local delivery (from this thread or, once another has published, from that one)."""
        return self._waiter.waits + self._own_waits

    @property
    def skipped(self) -> int:
        """Messages of newest_only subscriptions never handed to their callback (DDS and local)."""
        return self._skipped + (self.intra.skipped if self.intra is not None else 0)

    # --- entity set changes ----------------------------------------------------------------------------
    def wake(self) -> None:
        self._dirty = True
        with self._shutdown_lock:  # rclpy's wake() races shutdown() destroying the guard condition
            if self._guard is not None:
                self._guard.trigger()

    def every(self, period: float, tick, node: Node | None = None) -> Periodic:
        """Call ``tick(k, periods)`` at the absolute deadlines ``start + k period`` of the monotonic clock on
        this executor's thread (the wait is bounded by the next deadline): a loop that publishes here hands
        its messages to the local subscriptions without a cross-thread wake, and one thread holds the GIL
        for the whole sample (a plant's loop thread cost the executor thread a wake and a GIL hand-over per
        sample: 340 and 170 ms/s of CPU at 1 kHz on the 2-core VM). ``tick`` raising ends the spin as a
        callback does, naming ``node``."""
        periodic = Periodic(period, tick, node, time.monotonic())
        self._periodic.append(periodic)
        self.wake()
        return periodic

    def _run_periodic(self) -> None:
        for p in self._periodic:
            now = time.monotonic()
            if p.done or p.next_deadline() > now:
                continue
            due = int((now - p.start_time) / p.period)
            periods = max(1, due - p.k)
            p.overruns += periods - 1
            p.k += periods
            if not self._guarded(p.node, "timer", p.tick, p.k, periods):
                p.done = True
        self._periodic = [p for p in self._periodic if not p.done]

    def _wake_from_thread(self) -> None:
        with self._shutdown_lock:
            if self._guard is not None:
                self._guard.trigger()

    def _wake_local(self) -> None:
        """Another thread queued a local delivery: asleep on the wait thread's condition, a notify wakes the
        executor (the wait thread's rcl_wait goes on); else the guard condition ends its rcl_wait."""
        if not self._waiter.poke():
            self._wake_from_thread()

    def add_node(self, node: Node) -> bool:
        self._dirty = True
        added = super().add_node(node)
        if self.intra is not None:  # at once: what wraps a publisher later (the tap) wraps the local path
            self.intra.update(self.get_nodes())
        return added

    def remove_node(self, node: Node) -> None:
        self._dirty = True
        super().remove_node(node)

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        with self._shutdown_lock:  # flag and wake a spinning thread out of its wait, as rclpy does
            if not self._is_shutdown:
                self._is_shutdown = True
                if self._guard is not None:
                    self._guard.trigger()
        with self._spin_lock:  # then clean up once it is out (rclpy destroys the guard conditions)
            self._disarm()
            done = super().shutdown(timeout_sec)
            self._release()
            self._waiter.stop()
        return done

    def _disarm(self) -> None:
        """Take the wait set back from the wait thread (wake it with the guard condition)."""
        waiter = self._waiter
        while waiter.state != "idle":
            self._wake_from_thread()
            waiter.collect(DISARM_POLL)

    def _release(self) -> None:
        self._disarm()
        if self._ws is not None:
            self._ws.stack.close()
            self._ws = None

    def _build(self) -> _WaitSet:
        self._release()
        self._dirty = False
        self.rebuilds += 1
        stack = ExitStack()
        intra = self.intra
        if intra is not None:
            intra.update(self.get_nodes())
        ws_adds: list = []
        maps: dict[str, dict] = {k: {} for k in ("subscription", "timer", "service", "client", "guard")}
        waitables: list = []
        handlers: list = []
        counts = dict(subscription=0, guard=0, timer=0, client=0, service=0, event=0)

        def hold(kind: str, entity: Any, node: Node | None) -> None:
            handle = entity.handle
            stack.enter_context(handle)
            # subscriptions carry their newest_only mark, read once here rather than per message
            maps[kind][handle.pointer] = (
                (entity, node, getattr(entity, "_flexlink_newest", False),
                 intra.local(entity) if intra is not None else None) if kind == "subscription"
                else (entity, node))
            ws_adds.append((f"add_{'guard_condition' if kind == 'guard' else kind}", handle))
            counts[kind] += 1

        try:
            for node in self.get_nodes():
                for kind, entities in (("subscription", node.subscriptions), ("timer", node.timers),
                                       ("service", node.services), ("client", node.clients),
                                       ("guard", node.guards)):
                    for entity in entities:
                        hold(kind, entity, node)
                for waitable in node.waitables:
                    stack.enter_context(waitable)
                    if isinstance(waitable, EventHandler):
                        handlers.append((waitable, node))
                        continue
                    n = waitable.get_num_entities()
                    for kind, attr in (("subscription", "num_subscriptions"),
                                       ("guard", "num_guard_conditions"), ("timer", "num_timers"),
                                       ("client", "num_clients"), ("service", "num_services"),
                                       ("event", "num_events")):
                        counts[kind] += getattr(n, attr)
                    waitables.append((waitable, node))
            for guard in (self._guard, self._sigint_gc):
                hold("guard", guard, None)
            stack.enter_context(self._context.handle)
            order = ("subscription", "guard", "timer", "client", "service", "event")
            handle = _rclpy.WaitSet(*(counts[k] for k in order), self._context.handle)
            events = _rclpy.WaitSet(0, 0, 0, 0, 0, len(handlers), self._context.handle) if handlers else None
        except BaseException:
            stack.close()
            raise
        self._ws = _WaitSet(handle, stack, events, [(getattr(handle, add), h) for add, h in ws_adds],
                            waitables, handlers, maps["subscription"], maps["timer"], maps["service"],
                            maps["client"], maps["guard"])
        return self._ws

    # --- spinning ----------------------------------------------------------------------------------------
    def spin(self) -> None:
        while self._context.ok() and not self._is_shutdown:
            self.spin_once()

    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Wait at most ``timeout_sec`` (None: ``max_wait``; bounded by it) and run every ready callback."""
        try:
            with self._spin_lock:
                if self.intra is not None:
                    self.intra.owner = threading.get_ident()
                self._spin_once(timeout_sec)
        except (ShutdownException, ConditionReachedException):
            pass

    def spin_once_until_future_complete(self, future: Future, timeout_sec: float | TimeoutObject | None = None
                                        ) -> None:
        future.add_done_callback(lambda _: self.wake())
        if not future.done():
            self.spin_once(timeout_sec.timeout if isinstance(timeout_sec, TimeoutObject) else timeout_sec)

    def _spin_once(self, timeout_sec: float | None) -> None:
        if self._is_shutdown:
            raise ShutdownException()
        self._run_tasks()
        # entity changes first: a publisher created since the last build is wrapped for local delivery
        # before a tick publishes on it (else that message went over DDS, after the local ones)
        ws = self._ws if not self._dirty and self._ws is not None else self._build()
        if self._periodic:
            self._run_periodic()
        waiter = self._waiter
        intra = self.intra
        if intra is not None and intra.ready:
            # a chain of local deliveries (a lockstep container's never ends by itself), until DDS has
            # something: the wait thread waits on the set meanwhile, armed at most every DDS_POLL s (a
            # wait(0) on this thread instead cost about 100 us each time, 9 % of a lockstep container's)
            if waiter.state == "idle" and time.monotonic() >= self._next_poll and not self._arm(ws):
                return
            if not waiter.collect(0.0):
                with self._work_tracker:
                    intra.dispatch(self._guarded, LOCAL_BATCH)
                self._run_tasks()
                return
        else:
            if self._requests and self._slack():
                with self._work_tracker:
                    self._serve(self._requests.pop(0))
                return
            wait = self.max_wait
            if timeout_sec is not None and timeout_sec >= 0:
                wait = min(timeout_sec, wait)
            if self._periodic:  # not past the next deadline
                wait = max(0.0, min(wait, min(p.next_deadline() for p in self._periodic) - time.monotonic()))
            if wait > 0.0:
                for idle in self.on_idle:
                    idle()
            if self._periodic or (intra is not None and intra.foreign):
                # sleep to the deadline on the wait thread's condition (it ends there as clock_nanosleep
                # does; rcl_wait's timeout overslept by more than a period at times on the 2-core VM), or
                # until a local delivery from another thread pokes it
                if waiter.state == "idle" and not self._arm(ws):
                    return
                if not waiter.collect(wait):
                    self._poll_events_due(ws)
                    return
                if (error := waiter.error) is not None:
                    waiter.error = None
                    raise error
            elif not self._wait_here(ws, wait):
                return
        if self._is_shutdown:
            raise ShutdownException()
        if not self._context.ok():
            raise ExternalShutdownException()
        with self._work_tracker:
            self._dispatch(ws)
            if intra is not None:
                intra.dispatch(self._guarded, LOCAL_BATCH)
            self._next_poll = time.monotonic() + DDS_POLL
            self._poll_events_due(ws)
        self._run_tasks()

    def _fill(self, ws: _WaitSet) -> bool:
        """Re-add the held handles (rcl_wait cleared the slots that were not ready); False if another thread
        destroyed an entity since the build (built again next)."""
        handle = ws.handle
        handle.clear_entities()
        try:
            for add, h in ws.adds:
                add(h)
            for waitable, _ in ws.waitables:
                waitable.add_to_wait_set(handle)
        except InvalidHandle:
            self._dirty = True
            return False
        return True

    def _arm(self, ws: _WaitSet) -> bool:
        """Hand the filled wait set to the wait thread."""
        if not self._fill(ws):
            return False
        self._waiter.arm(ws.handle)
        return True

    def _wait_here(self, ws: _WaitSet, wait: float) -> bool:
        """rcl_wait on this thread (a process woken by DDS: the wait thread would add a thread switch per
        wake); False if the set could not be filled."""
        self._disarm()  # the periodic ticks that used the wait thread have ended
        if not self._fill(ws):
            return False
        ws.handle.wait(int(wait * 1e9))
        self._own_waits += 1
        return True

    def _poll_events_due(self, ws: _WaitSet) -> None:
        if ws.events is not None and (now := time.monotonic()) >= self._next_event_poll:
            self._next_event_poll = now + EVENT_POLL
            self._poll_events(ws)

    def _poll_events(self, ws: _WaitSet) -> None:
        events = ws.events
        events.clear_entities()
        try:
            for handler, _ in ws.event_handlers:
                handler.add_to_wait_set(events)
        except InvalidHandle:  # destroyed from another thread: polled again after the rebuild
            self._dirty = True
            return
        events.wait(0)
        self._run_waitables(events, ws.event_handlers)

    def _run_waitables(self, handle: Any, waitables: list) -> None:
        for waitable, node in waitables:
            if waitable.is_ready(handle) and self._live(waitable, node, "waitables"):
                data = waitable.take_data()
                for future in waitable._futures:
                    future._set_executor(self)
                self._guarded(node, "waitable", waitable.execute, data)

    def _live(self, entity: Any, node: Node | None, collection: str) -> bool:
        """After a callback changed the entity set, skip entities that were removed from their node."""
        return not self._dirty or node is None or entity in getattr(node, collection)

    def _dispatch(self, ws: _WaitSet) -> None:
        handle = ws.handle
        if ws.waitables:
            self._run_waitables(handle, ws.waitables)
        for pointer in handle.get_ready_entities("timer"):
            timer, node = ws.timers[pointer]
            if self._live(timer, node, "timers") and timer.handle.is_timer_ready():
                timer.handle.call_timer()
                self._guarded(node, "timer", timer.callback)
        for pointer in handle.get_ready_entities("subscription"):
            sub, node, newest, local = ws.subscriptions[pointer]
            if not self._live(sub, node, "subscriptions"):
                continue
            # one message per wake, as rclpy's executors: a subscription with more queued is ready again
            # at once, and a second take would mostly find nothing (a failed take costs half a good one);
            # a newest_only subscription takes until the queue is empty and keeps the last
            taken = self._take(sub, local)
            if taken is None:
                continue
            if newest:
                skipped = 0
                while (newer := self._take(sub, local)) is not None:
                    taken = newer
                    skipped += 1
                if skipped:
                    self._skipped += skipped
                    sub._flexlink_superseded += skipped
            if sub._callback_type is Subscription.CallbackType.MessageOnly:
                self._guarded(node, "subscription", sub.callback, taken[0])
            else:
                self._guarded(node, "subscription", sub.callback, *taken)
        for pointer in handle.get_ready_entities("guard_condition"):
            gc, node = ws.guards[pointer]
            if node is not None and gc.callback is not None and self._live(gc, node, "guards"):
                self._guarded(node, "guard condition", gc.callback)
        for pointer in handle.get_ready_entities("service"):
            srv, node = ws.services[pointer]
            if not self._live(srv, node, "services"):
                continue
            request, header = srv.handle.service_take_request(srv.srv_type.Request)
            if header is None:
                continue
            if self._requests or not self._slack():
                self._requests.append((srv, node, request, header))
                self.deferred += 1
            else:
                self._serve((srv, node, request, header))
        for pointer in handle.get_ready_entities("client"):
            client, node = ws.clients[pointer]
            if not self._live(client, node, "clients"):
                continue
            header, response = client.handle.take_response(client.srv_type.Response)
            if header is None:
                continue
            try:
                future = client.get_pending_request(header.request_id.sequence_number)
            except KeyError:
                continue  # the request was cancelled
            future._set_executor(self)
            future.set_result(response)

    def _slack(self) -> bool:
        """Whether a service may run now: no periodic tick, or the next one SERVICE_SLACK of a period away."""
        now = time.monotonic()
        return all(p.next_deadline() - now >= SERVICE_SLACK * p.period for p in self._periodic)

    def _serve(self, taken: tuple) -> None:
        srv, node, request, header = taken
        if node is not None and srv not in node.services:  # destroyed while its request waited
            return
        response = self._guarded(node, "service", srv.callback, request, srv.srv_type.Response())
        if isinstance(response, srv.srv_type.Response):
            srv.send_response(response, header)

    def _take(self, sub: Subscription, local: LocalSubscription | None) -> tuple | None:
        """The next message from DDS, past the copies of local publishers' messages (delivered already)."""
        while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
            if local is None:
                return taken
            if local.echoes and self.intra.is_echo(local, taken[1]):  # type: ignore[union-attr]
                continue
            if not IntraProcess.outside(local):
                return taken
        return None

    def _guarded(self, node: Node | None, entity: str, callback, *args):
        """Call ``callback``; a coroutine runs as a Task; an exception ends the spin naming the node."""
        try:
            result = callback(*args)
        except Exception as exc:
            raise CallbackError(node.get_name() if node else "executor", entity, exc) from exc
        if result is not None and inspect.iscoroutine(result):  # most callbacks return None: no check
            async def run(coro=result):
                return await coro
            task = Task(run, executor=self)
            with self._tasks_lock:
                self._tasks.append((task, None, node))
            return None
        return result

    def _run_tasks(self) -> None:
        if not self._tasks:
            return
        with self._tasks_lock:
            tasks = list(self._tasks)
        for task, _, node in tasks:
            if not task.done() and not task.executing():
                task()
                exc = task.exception()
                if exc is not None:
                    raise CallbackError(node.get_name() if node else "executor", "task", exc) from exc
        with self._tasks_lock:
            self._tasks = [t for t in self._tasks if not t[0].done()]
