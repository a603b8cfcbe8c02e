"""`cartdock ros detect`: GR (or any registered scan localizer) as a live ROS 2 dock detector.

Subscribes over DDS (`experiments.ros.dds`) to the LaserScan topics (sensor-data QoS), the odometry
topic, /tf_static (latched) and optionally a prior's topic (PoseWithCovarianceStamped of C in the
merge frame, `ScanPipeline.prior`), and sends what arrives through `experiments.ros.pipeline.ScanPipeline`,
the path `cartdock replay` runs on a bag, in replay's order within what one wake-up takes:
/tf_static and the prior, the newest odometry's twist, then the scans, then a belief update per
odometry message. The caller's
time of a merged scan is its newest scan's header stamp, so an episode gap in the stamps resets the
localizer as in a replay. Publishes (default QoS: reliable, keep last 10):

| topic                  | type                                    | when                                  |
|------------------------|-----------------------------------------|---------------------------------------|
| ``detected_dock_pose`` | geometry_msgs/PoseStamped               | per estimate (see below)              |
| ``/cart/belief``       | geometry_msgs/PoseWithCovarianceStamped | per odometry update with a belief     |
| ``/diagnostics``       | diagnostic_msgs/DiagnosticArray         | per merged scan, after its pose       |

The pose is C (the pin frame) in ``frame``, stamped with the merged scan's stamp: what Nav2's
``SimpleNonChargingDock`` takes from an external detector (``use_external_detection_pose``).
Before the first merged scan the diagnostic comes every 0.5 s: "listening" (OK) once every
subscribed sensor topic has a matched publisher, "waiting for publishers" (WARN) before. After it,
the diagnostic's status is OK with an estimate, WARN without; its values: ``scans`` and ``estimates``
(counts so far), ``stamp_ns`` (the merged scan's), ``n_points``, ``loc_ms`` (the localizer),
``latency_ms`` (from the arrival of the scan that completed the set to the pose's publication, or to
the diagnostic when there is no estimate) and ``rate_hz`` (merged scans per second over the last 10).

Errors (ValueError, one line on the command line): a scan or odometry topic with no publisher's
message within ``timeout`` s (listing the topics published on the domain), a scan frame with no
/tf_static chain or ``--extrinsic`` after ``timeout`` s, a scan whose beam count changes.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from dock_env.geometry import Pose2D
from dock_env.specs import CartSpec, LidarSpec
from experiments.ros import idl
from experiments.ros import messages as m
from experiments.ros.dds import DEFAULT, LATCHED, SENSOR_DATA, Node
from experiments.ros.pipeline import (
    BeliefUpdate,
    Localized,
    MissingTransformError,
    ScanPipeline,
    parse_extrinsic,
    scan_localizer,
)
from experiments.ros.scans import NS, stamp_ns
from experiments.runner.interrupts import SigintGuard

POSE_TOPIC, BELIEF_TOPIC, DIAGNOSTICS_TOPIC = "detected_dock_pose", "/cart/belief", "/diagnostics"
SCAN_TOPICS = ("/laser_0/scan", "/laser_1/scan")  # what `cartdock ros sim` and `cartdock record` publish
STATUS_NAME = "cartdock: dock detector"
LISTENING = "listening"  # the status before the first scan once every sensor topic has a publisher
IDLE_STATUS_PERIOD = 0.5  # s between statuses before the first merged scan


@dataclass(frozen=True)
class DetectTopics:
    """The topics `Detector` reads (``odom`` and ``prior`` "" for none) and writes."""

    scans: tuple[str, ...] = SCAN_TOPICS
    odom: str = "/odom"
    pose: str = POSE_TOPIC
    belief: str = BELIEF_TOPIC
    diagnostics: str = DIAGNOSTICS_TOPIC
    prior: str = ""  # a PoseWithCovarianceStamped prior of C in the merge frame ("" for none)


class Detector:
    """The live node: ``spin()`` until ``stop()`` returns True (checked at least every 0.1 s) or Ctrl-C."""

    def __init__(self, node: Node, pipeline: ScanPipeline, topics: DetectTopics, timeout: float = 10.0):
        if not (math.isfinite(timeout) and timeout > 0):
            raise ValueError(f"timeout must be > 0 s, got {timeout!r}")
        self.node, self.pipeline, self.topics, self.timeout = node, pipeline, topics, timeout
        # a wake-up's samples come reader by reader in this order: transforms and prior before the scans
        node.reader("/tf_static", idl.TFMessage, LATCHED)
        if topics.prior:
            node.reader(topics.prior, idl.PoseWithCovarianceStamped, DEFAULT)
        if topics.odom:
            node.reader(topics.odom, idl.Odometry, SENSOR_DATA)
        for topic in topics.scans:
            node.reader(topic, idl.LaserScan, SENSOR_DATA)
        self.pose_writer = node.writer(topics.pose, idl.PoseStamped, DEFAULT)
        self.belief_writer = node.writer(topics.belief, idl.PoseWithCovarianceStamped, DEFAULT)
        self.diagnostics_writer = node.writer(topics.diagnostics, idl.DiagnosticArray, DEFAULT)
        self.seen: set[str] = set()
        self.scans = self.estimates = 0
        self.latencies_ms: list[float] = []
        self._recent: deque[float] = deque(maxlen=10)  # monotonic times of the last merged scans
        self._last_idle_status = -math.inf
        self._deferred: int | None = None  # the time of complete scans waiting for their transforms

    def spin(self, stop: Callable[[], bool] = lambda: False, ready: Callable[[], None] = lambda: None) -> dict:
        """Call ``ready()``, then handle messages until ``stop()`` or SIGINT (Ctrl-C, acted on between two
        batches, from ``ready()`` on); returns the summary: counts and the latency median and p95 (ms)."""
        started = time.monotonic()
        with SigintGuard() as interrupted:  # Ctrl-C ends the loop between two batches
            ready()
            while not (stop() or interrupted.requested):
                batch = self.node.take(0.1)
                arrival = time.perf_counter()
                self.seen.update(topic for topic, _ in batch)
                odometry = [sample for topic, sample in batch if topic == self.topics.odom]
                if odometry:
                    self.pipeline.twist(odometry[-1])
                for topic, sample in batch:
                    if topic != self.topics.odom:
                        self._handle(topic, sample, arrival, time.monotonic() - started)
                for sample in odometry:
                    for update in self.pipeline.odometry(sample, stamp_ns(sample.header)):
                        self._belief(update)
                self._check_topics(time.monotonic() - started)
                if self.scans == 0:
                    self._waiting()
        return self.summary()

    def summary(self) -> dict:
        latencies = np.array(self.latencies_ms)
        return {"scans": self.scans, "estimates": self.estimates,
                "latency_ms_median": float(np.median(latencies)) if len(latencies) else math.nan,
                "latency_ms_p95": float(np.percentile(latencies, 95)) if len(latencies) else math.nan,
                "lidar": self.pipeline.lidar_info}

    def _waiting(self) -> None:
        """Before the first merged scan: a status every ``IDLE_STATUS_PERIOD`` s, "listening" once every
        subscribed sensor topic has a publisher matched (from then on no scan of theirs is dropped as
        coming from an unknown writer), else "waiting for publishers"."""
        now = time.monotonic()
        if now - self._last_idle_status < IDLE_STATUS_PERIOD:
            return
        self._last_idle_status = now
        topics = [*self.topics.scans, *([self.topics.odom] if self.topics.odom else [])]
        matched = all(self.node.readers[t].get_matched_publications() for t in topics)
        text = LISTENING if matched else "waiting for publishers"
        self.diagnostics_writer.write(idl.to_idl(m.diagnostics(0, STATUS_NAME, 0 if matched else 1, text,
                                                               {"scans": 0, "estimates": 0})))

    def _check_topics(self, elapsed: float) -> None:
        if elapsed <= self.timeout:
            return
        required = [*self.topics.scans, *([self.topics.odom] if self.topics.odom else [])]
        missing = [t for t in required if t not in self.seen]
        if missing:
            raise ValueError(f"no message on {', '.join(missing)} within {self.timeout:g} s on DDS domain "
                             f"{self.node.domain} (topics published there: "
                             f"{', '.join(self.node.published_topics()) or 'none'}; ROS_DOMAIN_ID sets the domain)")

    def _handle(self, topic: str, sample, arrival: float, elapsed: float) -> None:
        if topic == "/tf_static":
            self.pipeline.add_static(sample)
            deferred = self._deferred
            if deferred is not None:  # scans that waited for these transforms
                self._scan(lambda: self.pipeline.merge(deferred), deferred, arrival, elapsed)
        elif topic == self.topics.prior:
            self.pipeline.prior(sample)
        else:
            t_ns = stamp_ns(sample.header)
            self._scan(lambda: self.pipeline.scan(topic, sample, t_ns), t_ns, arrival, elapsed)

    def _scan(self, step: Callable[[], Localized | None], t_ns: int, arrival: float, elapsed: float) -> None:
        """Run a pipeline scan step; one that lacks a transform waits for /tf_static, up to the timeout."""
        try:
            localized = step()
        except MissingTransformError:
            if elapsed > self.timeout:
                raise
            self._deferred = t_ns
            return
        self._deferred = None
        if localized is not None:
            self._publish(localized, arrival)

    def _publish(self, localized: Localized, arrival: float) -> None:
        stamp = round(localized.stamp * NS)
        estimate = localized.estimate
        if estimate is not None:
            self.pose_writer.write(idl.to_idl(m.pose_stamped(stamp, self.pipeline.frame, estimate.pose)))
            self.estimates += 1
        latency = (time.perf_counter() - arrival) * 1000.0
        self.latencies_ms.append(latency)
        self.scans += 1
        self._recent.append(time.monotonic())
        rate = (len(self._recent) - 1) / (self._recent[-1] - self._recent[0]) if len(self._recent) > 1 else 0.0
        values = {"scans": self.scans, "estimates": self.estimates, "stamp_ns": stamp,
                  "n_points": localized.n_points, "loc_ms": f"{localized.ms:.3f}", "latency_ms": f"{latency:.3f}",
                  "rate_hz": f"{rate:.2f}"}
        level, text = (0, "estimate") if estimate is not None else (1, "no cart found in this scan")
        self.diagnostics_writer.write(idl.to_idl(m.diagnostics(stamp, STATUS_NAME, level, text, values)))

    def _belief(self, update: BeliefUpdate) -> None:
        if update.pose is not None:
            self.belief_writer.write(idl.to_idl(m.pose_with_covariance(
                update.stamp_ns, self.pipeline.frame, Pose2D(*update.pose), update.covariance)))


def detector(localizer: str = "gr", filter: str | None = None, scan_topics: Sequence[str] = SCAN_TOPICS,
             frame: str = "base_link", extrinsics: Sequence[str] = (), deskew: bool = True,
             topics: DetectTopics | None = None, cart: CartSpec | None = None, lidar: LidarSpec | None = None,
             timeout: float = 10.0, domain: int | None = None) -> Detector:
    """A `Detector` on DDS domain ``domain`` (default ``ROS_DOMAIN_ID``) with the options of
    `experiments.ros.replay.replay` (``localizer``, ``filter``, ``frame``, ``extrinsics`` as
    ``FRAME=x,y,yaw``, ``deskew``, ``lidar``: the noise a LaserScan does not carry); ``scan_topics``
    override ``topics.scans``. Bad options raise ValueError before any DDS entity is made."""
    make = scan_localizer(localizer, cart)
    given = dict(parse_extrinsic(text) for text in extrinsics)
    topics = replace(topics or DetectTopics(), scans=tuple(scan_topics))
    pipeline = ScanPipeline(make, list(topics.scans), frame, given, deskew, filter, lidar)
    return Detector(Node(domain), pipeline, topics, timeout)


class DetectionListener:
    """The other end of a `Detector`: its poses and merged scans' diagnostics as they arrive, and the
    lock-step waits (``wait_listening`` before the first scan is sent, ``wait_for_scans`` after each).

    ``expect(topics)`` counts the merged scans a detector on ``scan_topics`` makes from scans published
    on ``topics`` (a set completes when every topic has a new scan, as in `ScanPipeline.scan`);
    ``wait_for_scans()`` waits until the detector has reported every one of them (its diagnostic's
    ``scans``) and the poses it counted (``estimates``) have arrived."""

    def __init__(self, node: Node, topics: DetectTopics | None = None):
        self.node, self.topics = node, topics or DetectTopics()
        node.reader(self.topics.pose, idl.PoseStamped, DEFAULT)
        node.reader(self.topics.diagnostics, idl.DiagnosticArray, DEFAULT)
        self.poses: list[idl.PoseStamped] = []
        self.diagnostics: list[dict[str, str]] = []  # the merged scans' diagnostic values
        self.listening = False  # the detector said it listens to every sensor topic
        self.expected = 0
        self._pending: set[str] = set()

    def expect(self, topics: Sequence[str]) -> None:
        for topic in topics:
            if topic in self.topics.scans:
                self._pending.add(topic)
                if len(self._pending) == len(self.topics.scans):
                    self.expected, self._pending = self.expected + 1, set()

    def poll(self, timeout: float = 0.0) -> None:
        for topic, sample in self.node.take(timeout, (self.topics.pose, self.topics.diagnostics)):
            if topic == self.topics.pose:
                self.poses.append(sample)
            elif topic == self.topics.diagnostics:
                for status in (s for s in sample.status if s.name == STATUS_NAME):
                    values = {v.key: v.value for v in status.values}
                    if "stamp_ns" in values:  # a merged scan's
                        self.diagnostics.append(values)
                    self.listening = self.listening or status.message == LISTENING

    def wait_listening(self, timeout: float) -> None:
        """Wait until the detector says it listens to every sensor topic (ValueError after ``timeout`` s):
        a best-effort scan sent before its reader knows the writer would be dropped."""
        deadline = time.monotonic() + timeout
        while not self.listening:
            if time.monotonic() > deadline:
                raise ValueError(f"the detector did not report listening within {timeout:g} s (DDS domain "
                                 f"{self.node.domain})")
            self.poll(0.05)

    def reported(self) -> int:
        return int(self.diagnostics[-1]["scans"]) if self.diagnostics else 0

    def wait_for_scans(self, timeout: float) -> None:
        """Wait until every expected merged scan is reported and its pose, if any, is in
        (ValueError after ``timeout`` s)."""
        deadline = time.monotonic() + timeout
        while self.reported() < self.expected or \
                (self.diagnostics and len(self.poses) < int(self.diagnostics[-1]["estimates"])):
            if time.monotonic() > deadline:
                raise ValueError(f"the detector reported {self.reported()} of {self.expected} merged scans "
                                 f"within {timeout:g} s (DDS domain {self.node.domain})")
            self.poll(0.05)
