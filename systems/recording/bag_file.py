"""Bag files on disk: writing ROS 2 (MCAP or sqlite3) and ROS 1 bags, and
opening any of them for reading, with ``rosbags`` (pure Python).

Paths:
  * ROS 2 bags are folders (``metadata.yaml`` + the storage file). Written
    as ``run.mcap`` the bag is the folder ``run/`` holding ``run/run.mcap``
    (ROS 2's own layout: ``ros2 bag play run`` or ``run/run.mcap``); read as
    the folder, its ``.mcap`` / ``.db3`` file, or ``run.mcap`` for it.
  * ROS 1 bags are single ``.bag`` files.

The bag's custom data (ROS 2 ``metadata.yaml`` ``custom_data``) carries the
nominal period of each recorded topic (``closerange.period:<topic>`` [s],
the Python ``repr`` of the float), so a playback can reproduce the event
times of the recorded sensors exactly.
"""

from pathlib import Path

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer

from closerange.systems.recording import ros_messages as rm

FORMATS = ("mcap", "sqlite3", "ros1")
PERIOD_KEY = "closerange.period:"


def bag_location(path):
    """(path that rosbags opens, dialect) of a bag path, or RecordingError
    naming the path if there is no bag there: a ROS 1 ``.bag`` file, a
    ROS 2 bag folder, its ``.mcap`` / ``.db3`` storage file, or
    ``run.mcap`` standing for the folder ``run/`` that BagWriter wrote."""
    path = Path(path)
    if path.suffix == ".bag":
        if not path.is_file():
            raise rm.RecordingError(f"bag {path}: no such file")
        return path, "ros1"
    if path.is_dir() and (path / "metadata.yaml").is_file():
        return path, "ros2"
    if path.suffix in (".mcap", ".db3"):
        if path.is_file():
            return path, "ros2"
        folder = path.with_suffix("")
        if (folder / "metadata.yaml").is_file():
            return folder, "ros2"
    raise rm.RecordingError(
        f"bag {path}: not a ROS 1 .bag file, a ROS 2 bag folder with "
        f"metadata.yaml or a ROS 2 .mcap / .db3 file"
    )


class BagWriter:
    """Writes messages to a new bag (an external resource, as a Meshcat or
    an LCM channel is: the systems that write to it keep no state of
    their own).

    ``format``: ``mcap`` (ROS 2, default), ``sqlite3`` (ROS 2) or ``ros1``.
    A topic's connection is created with its first message. Use as a
    context manager or call :meth:`close`; an existing path is an error.
    """

    def __init__(self, path, format="mcap"):
        if format not in FORMATS:
            raise ValueError(f"format {format!r}: expected one of {FORMATS}")
        path = Path(path)
        self.format = format
        self.dialect = "ros1" if format == "ros1" else "ros2"
        if format == "ros1":
            self.path = path.with_suffix(".bag")
        else:
            self.path = path.with_suffix("") if path.suffix else path
        if self.path.exists():
            raise FileExistsError(f"bag {self.path} exists: not overwriting")
        if format == "ros1":
            self._writer = Ros1Writer(self.path)
        else:
            plugin = (
                StoragePlugin.MCAP
                if format == "mcap"
                else StoragePlugin.SQLITE3
            )
            self._writer = Ros2Writer(
                self.path, version=9, storage_plugin=plugin
            )
        self._writer.open()
        self._connections = {}
        self._periods = {}
        self._held_frame_writers = []
        self.closed = False

    def add_held_frame_writer(self, system):
        """Registers a recorder whose ``WriteHeldFrame(context)`` writes a
        frame captured less than a period before the end (see
        :meth:`write_held_frames`)."""
        self._held_frame_writers.append(system)

    def write_held_frames(self, root_context):
        """At the end of a simulation: each registered recorder writes the
        frame its sensor holds if no event wrote it yet (a discrete
        sensor's frame is written one period after its capture, so the
        frames of the last period would be lost). ``root_context``: the
        context of the diagram that holds the recorders."""
        for system in self._held_frame_writers:
            system.WriteHeldFrame(system.GetMyContextFromRoot(root_context))

    def set_period(self, topic, period):
        """Records the nominal period [s] of ``topic`` (ROS 2 only)."""
        self._periods[topic] = float(period)

    def write(self, topic, message, time_ns):
        """Writes ``message`` (a rosbags message of this bag's dialect) on
        ``topic`` at log time ``time_ns`` [ns]."""
        if self.closed:
            raise ValueError(f"bag {self.path} is closed")
        connection = self._connections.get(topic)
        if connection is None:
            connection = self._writer.add_connection(
                topic,
                message.__msgtype__,
                typestore=rm.typestore(self.dialect),
            )
            self._connections[topic] = connection
        self._writer.write(
            connection, int(time_ns), rm.serialize(self.dialect, message)
        )

    def close(self):
        if self.closed:
            return
        if self.format != "ros1":
            for topic, period in self._periods.items():
                self._writer.set_custom_data(PERIOD_KEY + topic, repr(period))
        self._writer.close()
        self.closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class BagReader:
    """A bag opened for reading (ROS 1 or ROS 2, any storage): a context
    manager around rosbags' ``AnyReader`` whose failures (missing file,
    truncated or corrupt storage) are RecordingErrors naming the bag."""

    def __init__(self, path):
        self.location, self.dialect = bag_location(path)
        self._reader = None

    def __enter__(self):
        try:
            reader = AnyReader(
                [self.location], default_typestore=rm.typestore(self.dialect)
            )
            reader.open()
        except (AnyReaderError, OSError, KeyError, ValueError) as err:
            raise rm.RecordingError(
                f"bag {self.location}: cannot be opened (truncated or "
                f"corrupt?): {err}"
            ) from None
        self._reader = reader
        return self

    def __exit__(self, *exc):
        self._reader.close()

    @property
    def topics(self):
        """{topic: message type} of the bag's connections."""
        return {c.topic: c.msgtype for c in self._reader.connections}

    def periods(self):
        """{topic: nominal period [s]} from the bag's custom data."""
        out = {}
        for reader in self._reader.readers:
            metadata = getattr(getattr(reader, "storage", None), "metadata", 0)
            custom = getattr(metadata, "custom", None)
            for key, value in (custom or {}).items():
                if key.startswith(PERIOD_KEY):
                    out[key[len(PERIOD_KEY) :]] = float(value)
        return out

    def span_ns(self):
        """[ns] from the bag's first message to its last (log times)."""
        return int(self._reader.end_time) - 1 - int(self._reader.start_time)

    def connections(self, topic):
        return [c for c in self._reader.connections if c.topic == topic]

    def messages(self, topics, start_ns=None, stop_ns=None):
        """Yields (topic, log time [ns], message) in log-time order for the
        given topics (log time in [start_ns, stop_ns)). A read failure
        (truncated storage) is a RecordingError naming the topic and the
        last good time."""
        connections = [
            c for c in self._reader.connections if c.topic in set(topics)
        ]
        if not connections:
            return
        last = (connections[0].topic, 0)
        try:
            for connection, time_ns, raw in self._reader.messages(
                connections=connections, start=start_ns, stop=stop_ns
            ):
                last = (connection.topic, time_ns)
                yield (
                    connection.topic,
                    time_ns,
                    self._reader.deserialize(raw, connection.msgtype),
                )
        except (AnyReaderError, OSError, KeyError, ValueError) as err:
            raise rm.RecordingError(
                f"bag {self.location}: unreadable after {rm.where(*last)} "
                f"(truncated or corrupt?): {err}"
            ) from None
