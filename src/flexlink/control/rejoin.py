"""Rejoining the reference after a loss of control: a smooth path from where the hub is back to the reference.

After the controller has commanded nothing for a while (its inputs went stale, a second plant made the ESO
refuse every sample, the node was stopped), the hub has coasted away from the reference: 0.27 rad at
0.26 rad/s after 2 s of zero torque in the middle of the default move. A law that meets that error at once
saturates (10 N m) and the bang excites the link across its modes; in the fault campaign the arm then rang
for over 6 s (final-5 s q_r RMSE 22-70 mrad against 0.17 quiet). This is the controller's bumpless transfer:
the law tracks ``q_r + p(t)``, where the offset ``p`` starts at the hub's measured offset from the reference,
position and rate, and falls to zero in ``duration`` seconds along a quintic with zero rate and
acceleration at its end, so the law meets no step and the reference is the original one after ``duration``.

The offset, with ``s = t / T`` (T = ``duration``), ``p0 = q - q_r`` and ``v0 = dq - dq_r`` at the start::

    p(t) = p0 g(s) + v0 T k(s),   g = 1 - 10 s^3 + 15 s^4 - 6 s^5,   k = s - 6 s^3 + 8 s^4 - 3 s^5

``g(0) = 1``, ``k'(0) = 1`` and every other value and first and second derivative of g and k at s = 0 and 1
is zero: the blended reference starts at the measured position and rate with the reference's acceleration,
and ends on the reference with its rate and acceleration.
"""

from __future__ import annotations

from flexlink.trajectory import RefSample


class Rejoin:
    """The offset path of the module docstring; :meth:`start` begins one, :meth:`__call__` applies it."""

    def __init__(self, duration: float) -> None:
        self.duration = duration  # s; 0: rejoin at once (the law meets the whole error)
        self._start_ns: int | None = None
        self._p0 = self._v0 = 0.0
        self.count = 0  # rejoins started (a run summary's figure)

    @property
    def active(self) -> bool:
        return self._start_ns is not None

    def start(self, ns: int, q: float, dq: float, ref: RefSample) -> None:
        """Begin at stamp ``ns`` from the hub's measured angle ``q`` and rate ``dq`` [rad, rad/s]."""
        if self.duration <= 0.0:
            return
        self._start_ns, self._p0, self._v0 = ns, q - ref.position, dq - ref.velocity
        self.count += 1

    def __call__(self, ns: int, ref: RefSample) -> RefSample:
        """The reference the law tracks at stamp ``ns``: ``ref`` plus the offset (``ref`` once it ended)."""
        if self._start_ns is None:
            return ref
        T = self.duration
        s = (ns - self._start_ns) * 1e-9 / T
        if s >= 1.0 or s < 0.0:
            self._start_ns = None
            return ref
        s2, s3 = s * s, s * s * s
        g = 1.0 - s3 * (10.0 - 15.0 * s + 6.0 * s2)
        dg = -s2 * (30.0 - 60.0 * s + 30.0 * s2)
        ddg = -s * (60.0 - 180.0 * s + 120.0 * s2)
        k = s - s3 * (6.0 - 8.0 * s + 3.0 * s2)
        dk = 1.0 - s2 * (18.0 - 32.0 * s + 15.0 * s2)
        ddk = -s * (36.0 - 96.0 * s + 60.0 * s2)
        p0, v0 = self._p0, self._v0
        return RefSample(
            ref.position + p0 * g + v0 * T * k,
            ref.velocity + (p0 * dg + v0 * T * dk) / T,
            ref.acceleration + (p0 * ddg + v0 * T * ddk) / (T * T),
        )
