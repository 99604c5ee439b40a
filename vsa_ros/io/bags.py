"""
rosbag2 reading and writing through ``rosbags``, for users without ros2cli.

Messages are stored as the serialized CDR bytes received from the middleware (raw subscriptions),
never re-serialised: rosbags refuses rclpy's ``serialize_message()`` output when a message ends in
an empty float64 array (ros2-from-pip.md, "Bags"), while the bytes received always decode.

A bag is written into a hidden temporary directory next to its final path and renamed into place
when it is closed, so a finished bag is never half-written: a crash leaves only the temporary
directory (``.<name>.partial-<pid>``), and an existing bag is never overwritten. Once closed, the
bag looks as ``ros2 bag record`` leaves it: ``<name>/<name>_0.db3`` (or ``.mcap``) and
``metadata.yaml``, with each topic's offered QoS profiles.

Type definitions come from rosbags' Jazzy type store; types it does not know (``vsa_interfaces``)
are read from the installed ``share/<package>/msg/<Type>.msg`` files found under
``AMENT_PREFIX_PATH`` and the interpreter prefix.

"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from functools import partial
import os
from pathlib import Path
import shutil
import sys
from typing import Any, Callable, Iterable, Iterator, Sequence

from rosbags.interfaces import (
    Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime)
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
from rosbags.typesys.store import Typestore

#: Storage formats accepted by :class:`BagWriter`.
STORAGE_FORMATS = ('sqlite3', 'mcap')


class BagError(Exception):
    """A bag cannot be read or written (missing, corrupt, unknown type, topic absent)."""


@dataclass(frozen=True)
class BagMessage:
    """
    One stored message.

    Attributes
    ----------
    topic : str
        Topic name as recorded.
    msgtype : str
        ROS type name, e.g. ``sensor_msgs/msg/JointState``.
    timestamp : int
        Receive time [ns].
    data : bytes
        Serialized CDR bytes.

    """

    topic: str
    msgtype: str
    timestamp: int
    data: bytes


@dataclass(frozen=True)
class OfferedQos:
    """
    The QoS a publisher offered, as far as recording and replaying need it.

    Attributes
    ----------
    reliable : bool
        Reliable (else best effort).
    transient_local : bool
        Transient local, i.e. latched (else volatile).
    depth : int
        History depth (keep last); 0 where it is not known (a remote publisher's).

    """

    reliable: bool = True
    transient_local: bool = False
    depth: int = 10


def _to_rosbags_qos(qos: OfferedQos) -> Qos:
    zero = QosTime(sec=0, nsec=0)
    # Infinite deadline, lifespan and lease, written as ros2 bag record writes them for
    # "default": 0 s.
    return Qos(QosHistory.KEEP_LAST, int(qos.depth),
               QosReliability.RELIABLE if qos.reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if qos.transient_local else QosDurability.VOLATILE,
               zero, zero, QosLiveliness.AUTOMATIC, zero, False)


def _from_rosbags_qos(qos: Qos) -> OfferedQos:
    return OfferedQos(reliable=qos.reliability != QosReliability.BEST_EFFORT,
                      transient_local=qos.durability == QosDurability.TRANSIENT_LOCAL,
                      depth=max(int(qos.depth), 0))


def replay_qos(offered: Sequence[OfferedQos], depth: int) -> OfferedQos:
    """
    Return the QoS to replay a topic with, from the profiles its publishers offered.

    As ``ros2 bag play``: reliable unless a publisher was best effort, latched only if every
    publisher was (then with their largest known depth, at least 1: what a late subscriber
    receives); with nothing recorded, reliable and volatile.

    Parameters
    ----------
    offered : sequence of OfferedQos
        The recorded profiles (one per publisher).
    depth : int
        Publisher depth of a volatile topic.

    """
    if not offered:
        return OfferedQos(True, False, depth)
    latched = all(q.transient_local for q in offered)
    return OfferedQos(reliable=all(q.reliable for q in offered), transient_local=latched,
                      depth=max(1, *(q.depth for q in offered)) if latched else depth)


def _split_type(msgtype: str) -> tuple[str, str, str]:
    parts = msgtype.split('/')
    if len(parts) != 3 or not all(parts):
        raise BagError(f'type name must look like "package/msg/Type", got {msgtype!r}')
    return parts[0], parts[1], parts[2]


def _share_dirs() -> list[Path]:
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    seen: list[Path] = []
    for prefix in prefixes:
        share = Path(prefix) / 'share'
        if share not in seen:
            seen.append(share)
    return seen


def find_message_definition(msgtype: str) -> str:
    """
    Return the ``.msg`` text of an installed message type.

    Parameters
    ----------
    msgtype : str
        ROS type name, ``package/msg/Type``.

    Raises
    ------
    BagError
        If no installed package provides the definition.

    """
    package, kind, name = _split_type(msgtype)
    for share in _share_dirs():
        candidate = share / package / kind / f'{name}.msg'
        if candidate.is_file():
            return candidate.read_text()
    raise BagError(f'no message definition for {msgtype} under '
                   f'{", ".join(str(s) for s in _share_dirs())}')


def make_typestore(msgtypes: Iterable[str] = ()) -> Typestore:
    """
    Return a Jazzy type store that also knows the given (installed) types.

    Parameters
    ----------
    msgtypes : iterable of str
        Type names that must be known; those missing from the Jazzy store are registered from
        their installed ``.msg`` files, with the types they use, recursively.

    """
    store = get_typestore(Stores.ROS2_JAZZY)
    visiting: set[str] = set()

    def register(msgtype: str) -> None:
        if msgtype in store.fielddefs:
            return
        if msgtype in visiting:
            raise BagError(f'message definition of {msgtype} refers to itself')
        visiting.add(msgtype)
        types = get_types_from_msg(find_message_definition(msgtype), msgtype)
        for _, fields in types.values():
            for _, field in fields:
                for used in _referenced_types(field):
                    if used not in types:
                        register(used)
        store.register(types)

    for msgtype in msgtypes:
        register(msgtype)
    return store


def _referenced_types(field: object) -> list[str]:
    # Field descriptions are nested tuples (kind, detail); a NAME node carries a type name.
    found: list[str] = []

    def walk(node: object) -> None:
        if isinstance(node, tuple):
            if len(node) == 2 and getattr(node[0], 'name', None) == 'NAME' and \
                    isinstance(node[1], str):
                found.append(node[1])
                return
            for item in node:
                walk(item)

    walk(field)
    return found


class BagWriter:
    """
    Write a rosbag2 bag of raw serialized messages, atomically at close.

    Parameters
    ----------
    path : str or Path
        Final bag directory; must not exist.
    storage : str
        ``'sqlite3'`` or ``'mcap'``.
    typestore : Typestore, optional
        Store to take definitions and hashes from; built on demand otherwise.

    """

    def __init__(self, path: str | os.PathLike[str], storage: str = 'sqlite3',
                 typestore: Typestore | None = None) -> None:
        if storage not in STORAGE_FORMATS:
            raise ValueError(f'storage must be one of {STORAGE_FORMATS}, got {storage!r}')
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'{self.path} exists already, not overwriting')
        if not self.path.parent.is_dir():
            raise BagError(f'directory {self.path.parent} does not exist')
        self.temp_path = self.path.parent / f'.{self.path.name}.partial-{os.getpid()}'
        if self.temp_path.exists():
            shutil.rmtree(self.temp_path)
        self._typestore = typestore
        plugin = StoragePlugin.SQLITE3 if storage == 'sqlite3' else StoragePlugin.MCAP
        # sqlite3 objects may only be used by the thread that created them, and subscription
        # callbacks may run on any executor thread: every storage call runs on one worker
        # thread, which also keeps disk latency out of the callbacks.
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix='bag-writer')
        self._pending: Future[None] | None = None
        self._writer = Writer(self.temp_path, version=Writer.VERSION_LATEST,
                              storage_plugin=plugin)
        self._run(self._writer.open)
        self._connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self.closed = False

    def _run(self, function: Callable[..., Any], *args: Any) -> Any:
        # Run on the worker thread and wait; raises what the call raised.
        return self._worker.submit(function, *args).result()

    def _check_pending(self) -> None:
        if self._pending is not None and self._pending.done():
            error = self._pending.exception()
            self._pending = None
            if error is not None:
                raise BagError(f'writing to {self.temp_path} failed: {error}') from error

    @property
    def topics(self) -> dict[str, str]:
        """Map of the added topics to their type names."""
        return {topic: conn.msgtype for topic, conn in self._connections.items()}

    def add_topic(self, topic: str, msgtype: str,
                  offered_qos: Sequence[OfferedQos] = ()) -> None:
        """
        Add a topic of the given type (``package/msg/Type``).

        Parameters
        ----------
        topic : str
            Topic name.
        msgtype : str
            ROS type name.
        offered_qos : sequence of OfferedQos
            What the topic's publishers offered (``offered_qos_profiles``; players replay it).

        """
        if topic in self._connections:
            raise BagError(f'topic {topic} added twice')
        _split_type(msgtype)
        if self._typestore is None or msgtype not in self._typestore.fielddefs:
            known = [c.msgtype for c in self._connections.values()] + [msgtype]
            self._typestore = make_typestore(known)
        try:
            self._connections[topic] = self._run(
                partial(self._writer.add_connection, topic, msgtype,
                        typestore=self._typestore,
                        offered_qos_profiles=[_to_rosbags_qos(q) for q in offered_qos]))
        except WriterError as error:
            raise BagError(str(error)) from error
        self.counts[topic] = 0

    def write(self, topic: str, timestamp: int, data: bytes | memoryview) -> None:
        """
        Store one serialized message.

        Parameters
        ----------
        topic : str
            A topic added with :meth:`add_topic`.
        timestamp : int
            Receive time [ns].
        data : bytes
            Serialized CDR bytes as received.

        """
        if self.closed:
            raise BagError('bag is closed')
        try:
            connection = self._connections[topic]
        except KeyError:
            raise BagError(f'topic {topic} was not added') from None
        self._check_pending()
        self._pending = self._worker.submit(self._writer.write, connection, int(timestamp),
                                            bytes(data))
        self.counts[topic] += 1

    def close(self) -> Path:
        """Finish the bag and move it to its final path; return that path."""
        if not self.closed:
            self.closed = True
            try:
                self._run(self._writer.close)  # after every queued write
            finally:
                self._worker.shutdown()
            self._check_pending()
            self._rename_storage_files()
            os.replace(self.temp_path, self.path)
        return self.path

    def _rename_storage_files(self) -> None:
        # rosbags names the storage file after the (temporary, hidden) directory; ros2 bag
        # record names it <name>_0.<ext>, which users copy with `cp bag/*` and tools expect.
        metadata = self.temp_path / 'metadata.yaml'
        text = metadata.read_text()
        for file in sorted(self.temp_path.iterdir()):
            if file.name != 'metadata.yaml' and file.name.startswith(self.temp_path.name):
                name = f'{self.path.name}_0' + file.name[len(self.temp_path.name):]
                os.replace(file, self.temp_path / name)
                text = text.replace(file.name, name)
        tmp = metadata.with_name('metadata.yaml.tmp')
        tmp.write_text(text)
        os.replace(tmp, metadata)

    def abort(self) -> None:
        """Discard the bag (the temporary directory is removed, the final path never appears)."""
        if not self.closed:
            self.closed = True
            try:
                self._run(self._writer.close)
            except Exception:  # discarding anyway: a failing close changes nothing
                pass
            finally:
                self._worker.shutdown()
                shutil.rmtree(self.temp_path, ignore_errors=True)

    def __enter__(self) -> BagWriter:
        """Return self."""
        return self

    def __exit__(self, exc_type: object, exc: object, traceback: object) -> None:
        """Close the bag; what was written before an exception is kept."""
        self.close()


def bag_topics(path: str | os.PathLike[str]) -> dict[str, tuple[str, int]]:
    """
    Return ``{topic: (msgtype, message_count)}`` of a bag.

    Parameters
    ----------
    path : str or Path
        Bag directory.

    """
    try:
        with Reader(Path(path)) as reader:
            result: dict[str, tuple[str, int]] = {}
            for connection in reader.connections:
                _, count = result.get(connection.topic, (connection.msgtype, 0))
                result[connection.topic] = (connection.msgtype, count + connection.msgcount)
            return result
    except (ReaderError, OSError, KeyError, ValueError) as error:
        raise BagError(f'cannot read bag {path}: {error}') from error


def bag_offered_qos(path: str | os.PathLike[str]) -> dict[str, list[OfferedQos]]:
    """
    Return each topic's recorded ``offered_qos_profiles`` (empty lists where none were stored).

    Parameters
    ----------
    path : str or Path
        Bag directory.

    """
    try:
        with Reader(Path(path)) as reader:
            result: dict[str, list[OfferedQos]] = {}
            for connection in reader.connections:
                profiles = getattr(connection.ext, 'offered_qos_profiles', None) or []
                result.setdefault(connection.topic, []).extend(
                    _from_rosbags_qos(q) for q in profiles)
            return result
    except (ReaderError, OSError, KeyError, ValueError) as error:
        raise BagError(f'cannot read bag {path}: {error}') from error


def read_bag(path: str | os.PathLike[str],
             topics: Sequence[str] | None = None) -> Iterator[BagMessage]:
    """
    Yield a bag's messages in timestamp order.

    Parameters
    ----------
    path : str or Path
        Bag directory.
    topics : sequence of str, optional
        Only these topics (all if None).

    Raises
    ------
    BagError
        If the bag is missing or unreadable.

    """
    try:
        with Reader(Path(path)) as reader:
            connections = [c for c in reader.connections
                           if topics is None or c.topic in topics]
            if not connections:
                return  # rosbags reads every connection when given none
            for connection, timestamp, data in reader.messages(connections=connections):
                yield BagMessage(connection.topic, connection.msgtype, int(timestamp),
                                 bytes(data))
    except (ReaderError, OSError, KeyError) as error:
        raise BagError(f'cannot read bag {path}: {error}') from error
    except Exception as error:  # sqlite3.DatabaseError and mcap errors have no common base.
        if type(error).__module__.startswith(('sqlite3', 'rosbags')):
            raise BagError(f'cannot read bag {path}: {error}') from error
        raise


def deserialize(typestore: Typestore, data: bytes, msgtype: str) -> object:
    """
    Decode serialized CDR bytes into a rosbags message object.

    Parameters
    ----------
    typestore : Typestore
        A store that knows ``msgtype``.
    data : bytes
        Serialized message.
    msgtype : str
        ROS type name.

    Raises
    ------
    BagError
        If the bytes do not decode as ``msgtype``.

    """
    try:
        return typestore.deserialize_cdr(data, msgtype)
    except Exception as error:  # rosbags raises assorted struct/index/value errors.
        raise BagError(f'corrupt {msgtype} message: {error}') from error
