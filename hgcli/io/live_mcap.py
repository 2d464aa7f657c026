"""An MCAP file written as commands go out, readable while it grows (``guide --realtime``).

ROS 2 CDR messages, as :mod:`hgcli.io.mcap_export` writes them: ``/joint_states``
(``sensor_msgs/msg/JointState``: position, velocity and, in ``effort``, nothing) and
``/joint_trajectory_controller/joint_trajectory`` (``trajectory_msgs/msg/JointTrajectory``
with one point: position, velocity, acceleration, ``time_from_start`` 0), one of each per
controller cycle.

Unlike every other output of hgcli this file is not written atomically: it is meant to be
read while it grows. Messages go into small compressed chunks, and the writer flushes at
least every ``flush_s``, so a reader that reads records in order (``mcap``'s
``NonSeekingReader``, or ``mcap cat``) sees every message up to the last flush; after
:meth:`LiveMcapWriter.close` the file has its summary and index like any MCAP. A run that
dies leaves the chunks written so far readable.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import BinaryIO

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F64
from hgcli.errors import ExportError

JOINT_STATES = "/joint_states"
TRAJECTORY = "/joint_trajectory_controller/joint_trajectory"


class LiveMcapWriter:
    """Append commands to ``path`` (overwritten), flushing every ``flush_s`` seconds."""

    def __init__(self, path: Path | str, joint_names: tuple[str, ...], *,
                 flush_s: float = 0.25, chunk_size: int = 64 << 10) -> None:
        from mcap.writer import CompressionType, Writer

        from hgcli.io.messages import MessageFactory
        from hgcli.io.qos import offered_qos_yaml

        self.path = Path(path)
        self.joint_names = list(joint_names)
        self.flush_ns = int(flush_s * 1e9)
        try:
            self._fh: BinaryIO = self.path.open("wb")
        except OSError as err:
            raise ExportError(f"{self.path}: cannot write the live MCAP file "
                              f"({err.strerror or err})") from None
        self._factory = MessageFactory(2)
        self._writer = Writer(self._fh, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="hgcli live")
        self._channels: dict[str, int] = {}
        for topic, msgtype in ((JOINT_STATES, "sensor_msgs/msg/JointState"),
                               (TRAJECTORY, "trajectory_msgs/msg/JointTrajectory")):
            text, _ = self._factory.msgdef(msgtype)
            schema = self._writer.register_schema(name=msgtype, encoding="ros2msg",
                                                  data=text.encode())
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="cdr", schema_id=schema,
                metadata={"offered_qos_profiles": offered_qos_yaml(False)})
        self._packers()
        self._seq = 0
        self._last_flush = time.perf_counter_ns()
        self.messages = 0
        self.closed = False

    def _packers(self) -> None:
        """Column packers (template messages serialized once, numbers patched in)."""
        f = self._factory
        n = len(self.joint_names)
        state = f.default("sensor_msgs/msg/JointState", header=f.header(0),
                          name=self.joint_names, position=np.zeros(n), velocity=np.zeros(n))
        self._pack_state = f.packer(state, [("header", "stamp", "sec"),
                                            ("header", "stamp", "nanosec"),
                                            ("position",), ("velocity",)])
        point = f.default("trajectory_msgs/msg/JointTrajectoryPoint", positions=np.zeros(n),
                          velocities=np.zeros(n), accelerations=np.zeros(n))
        command = f.default("trajectory_msgs/msg/JointTrajectory", header=f.header(0),
                            joint_names=self.joint_names, points=[point])
        self._pack_command = f.packer(command, [
            ("header", "stamp", "sec"), ("header", "stamp", "nanosec"),
            ("points", 0, "positions"), ("points", 0, "velocities"),
            ("points", 0, "accelerations")])

    def write(self, t_ns: NDArray[np.int64], q: F64, dq: F64, ddq: F64) -> None:
        """Commands of some controller cycles: times ``t_ns`` (M,) (ns; MCAP log times are
        unsigned, so negative times are written as 0), positions, velocities and
        accelerations (M, n)."""
        from hgcli.io.columnar import rows_to_bytes

        t = np.maximum(np.asarray(t_ns, np.int64).reshape(-1), 0)
        if len(t) == 0:
            return
        sec, nsec = np.divmod(t, 1_000_000_000)
        states = rows_to_bytes(self._pack_state.pack([sec, nsec, q, dq]))
        commands = rows_to_bytes(self._pack_command.pack([sec, nsec, q, dq, ddq]))
        add = self._writer.add_message
        js, jt = self._channels[JOINT_STATES], self._channels[TRAJECTORY]
        for k, stamp in enumerate(t.tolist()):
            self._seq += 1
            add(js, log_time=stamp, publish_time=stamp, data=states[k], sequence=self._seq)
            add(jt, log_time=stamp, publish_time=stamp, data=commands[k], sequence=self._seq)
        self.messages += 2 * len(t)
        now = time.perf_counter_ns()
        if now - self._last_flush >= self.flush_ns:
            self.flush()

    def flush(self) -> None:
        """Close the chunk in progress and push it to the file (readers see it now)."""
        self._writer.flush()
        self._last_flush = time.perf_counter_ns()

    def close(self) -> Path:
        """Write the summary and footer; the file is then a complete MCAP."""
        if not self.closed:
            self.closed = True
            self._writer.finish()
            self._fh.close()
        return self.path


def read_live_mcap(path: Path | str) -> dict[str, list[tuple[int, object]]]:
    """Decode every message of an MCAP file that may still be growing (or was cut off):
    records are read in order up to the last complete one. Returns per topic a list of
    (log time ns, decoded ROS 2 message)."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Chunk, Message, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk
    from mcap_ros2.decoder import DecoderFactory

    factory = DecoderFactory()
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders: dict[int, object] = {}
    out: dict[str, list[tuple[int, object]]] = {}

    def take(rec: object) -> None:
        if isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
        elif isinstance(rec, Message):
            ch = channels[rec.channel_id]
            if rec.channel_id not in decoders:
                decoders[rec.channel_id] = factory.decoder_for(ch.message_encoding,
                                                               schemas[ch.schema_id])
            decode = decoders[rec.channel_id]
            out.setdefault(ch.topic, []).append((rec.log_time, decode(rec.data)))  # type: ignore[operator]

    with Path(path).open("rb") as fh:
        try:
            for rec in StreamReader(fh, skip_magic=False).records:
                if isinstance(rec, Chunk):
                    for inner in breakup_chunk(rec):
                        take(inner)
                else:
                    take(rec)
        except (McapError, EOFError, ValueError):
            pass  # the end of what was flushed so far
    return out
