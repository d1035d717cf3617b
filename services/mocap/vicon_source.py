"""Vicon DataStream (Tracker, Nexus, Shogun) through the optional ``pyvicon-datastream`` package.

Each subject is one body (kind ``subject``): its root segment's global translation (mm, converted
to m here) and global rotation quaternion. The client asks for z-up axes (Forward, Left, Up), so
``world.up_axis`` is ``z``. An occluded segment (the SDK returns no pose) is an untracked body.

Tested at the boundary only: :func:`subject_body` (what the SDK returns -> :class:`Body`) is
checked in ``tests/services/mocap``; no Vicon server is available to exercise :meth:`ViconSource.run`.
Without the package, the source fails with how to install it (``pip install .[mocap]``).
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Sequence

from services.mocap.config import ViconSettings
from services.mocap.frames import Body, BodyFrame
from services.mocap.sources import Sink, SourceError

MM = 1e-3
INSTALL_HINT = (
    "the vicon source needs the pyvicon-datastream package: pip install .[mocap] "
    "(it compiles the Vicon DataStream SDK: a C++ compiler, cmake and the Python headers are needed)"
)

log = logging.getLogger("sm2ith.mocap.vicon")


def subject_body(subject: str, translation_mm: Sequence[float] | None,
                 quaternion_wxyz: Sequence[float] | None) -> Body:  # fmt: skip
    """One subject as a body: position in m, quaternion reordered to (x, y, z, w).

    ``None`` (what pyvicon-datastream returns for an occluded segment) makes an untracked body.
    """
    if translation_mm is None:
        return Body(subject, "subject", (math.nan,) * 3, None, tracked=False)
    if len(translation_mm) != 3:
        raise ValueError(f"subject {subject!r}: translation has {len(translation_mm)} values, expected 3")
    position = tuple(float(v) * MM for v in translation_mm)
    orientation = None
    if quaternion_wxyz is not None:
        if len(quaternion_wxyz) != 4:
            raise ValueError(f"subject {subject!r}: quaternion has {len(quaternion_wxyz)} values, expected 4")
        w, x, y, z = (float(v) for v in quaternion_wxyz)
        orientation = (x, y, z, w)
    return Body(subject, "subject", position, orientation)  # type: ignore[arg-type]


def _import_pyvicon():
    try:
        import pyvicon_datastream as pv  # noqa: PLC0415 - optional dependency
    except ImportError as exc:
        raise SourceError(f"{INSTALL_HINT} ({exc})") from None
    return pv


class ViconSource:
    kind = "vicon"

    def __init__(self, settings: ViconSettings) -> None:
        self.settings = settings
        self.pv = _import_pyvicon()  # fail at start-up, not in the reading thread

    def describe(self) -> str:
        return f"Vicon DataStream at {self.settings.server}"

    def _connect(self, stop: threading.Event, sink: Sink):
        pv = self.pv
        while not stop.is_set():
            client = pv.PyViconDatastream()
            result = client.connect(self.settings.server)
            if result == pv.Result.Success:
                client.enable_segment_data()
                client.set_stream_mode(pv.StreamMode.ServerPush)
                client.set_axis_mapping(pv.Direction.Forward, pv.Direction.Left, pv.Direction.Up)
                log.info("Vicon: connected to %s (SDK %s)", self.settings.server, getattr(client, "__version__", "?"))
                sink.status(f"Vicon at {self.settings.server}")
                return client
            log.warning("Vicon: cannot connect to %s (%s), retrying in %.1f s", self.settings.server, result.name,
                        self.settings.retry_s)  # fmt: skip
            stop.wait(self.settings.retry_s)
        return None

    def _frame(self, client) -> BodyFrame:
        bodies = []
        for index in range(client.get_subject_count()):
            subject = client.get_subject_name(index)
            root = client.get_subject_root_segment_name(subject)
            translation = client.get_segment_global_translation(subject, root)
            quaternion = client.get_segment_global_quaternion(subject, root)
            bodies.append(subject_body(subject, translation, quaternion))
        return BodyFrame(tuple(bodies))

    def run(self, stop: threading.Event, sink: Sink) -> None:
        pv = self.pv
        client = None
        while not stop.is_set():
            if client is None:
                client = self._connect(stop, sink)
                continue
            result = client.get_frame()
            if result == pv.Result.Success:
                try:
                    sink.frame(self._frame(client))
                except (TypeError, ValueError) as exc:
                    sink.reject(f"vicon/{self.settings.server}", str(exc))
            elif result in (pv.Result.NotConnected, pv.Result.ClientConnectionFailed):
                log.warning("Vicon: connection to %s lost (%s)", self.settings.server, result.name)
                client = None
            else:  # NoFrame: nothing new yet
                stop.wait(0.005)
        if client is not None:
            client.disconnect()
