"""Training over several processes or hosts with ``jax.distributed`` (JAX's own multi-host runtime).

Every process runs the same command, with its own ``--process-id`` (or under SLURM, one ``srun`` task each):
:func:`initialize` joins them through the coordinator (process 0, ``HOST:PORT``), after which ``jax.devices()``
lists the devices of every process and the run's arrays are global arrays sharded across all of them
(:mod:`jaxcook.rl.sharding`); ``jit`` compiles one SPMD program and runs the collectives itself (gloo on CPU,
NCCL on GPU).

Process 0, the *lead*, alone reads and writes the run directory; every other process receives what the lead
read (the saved training state, the kept checkpoints) and what it decided (resume, refuse, an error) through
JAX collectives (:func:`on_lead`, :func:`broadcast_tree`), so the hosts need no shared filesystem, and an
error found by the lead ends every process with the same message. Before anything else the processes compare
their settings (:func:`agree`) and refuse to start when they differ.

A process that cannot reach the coordinator, or a coordinator whose processes do not all join, ends with a
one-line error after ``timeout`` seconds instead of waiting, or aborting inside JAX's runtime. Once joined, a
process that dies ends the others through JAX's own health checks (after the heartbeat or shutdown timeout).
"""

from __future__ import annotations

import dataclasses
import errno
import hashlib
import json
import math
import os
import socket
import sys
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import jax
import numpy as np
from flax import serialization
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P


class DistributedError(ValueError):
    """Processes that cannot start or go on together (unreachable coordinator, settings that differ, ...)."""


@dataclasses.dataclass(frozen=True)
class Cluster:
    """Where this process stands: ``num_processes == 1`` is the ordinary single-process run."""

    num_processes: int = 1
    process_id: int = 0
    coordinator: str | None = None  # HOST:PORT of process 0
    timeout: int = 300  # seconds to join (and, once joined, for a dead process's peers to give up)
    source: str = "single"  # "single", "flags" or "slurm"

    @property
    def host_port(self) -> tuple[str, int]:
        return parse_address(self.coordinator)


def parse_address(address: str | None) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:PORT`` for IPv6) as (host, port); a clear error otherwise."""
    host, sep, port = (address or "").rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise DistributedError(f"the coordinator is HOST:PORT (e.g. node001:12345), got {address!r}")
    return host, int(port)


def slurm_first_host(node_list: str) -> str:
    """The first host of a SLURM node list: ``node001``, ``node[001-004,007],gpu2`` -> ``node001``."""
    depth, end = 0, len(node_list)
    for i, ch in enumerate(node_list):
        depth += (ch == "[") - (ch == "]")
        if ch == "," and depth == 0:
            end = i
            break
    head = node_list[:end]
    if "[" not in head:
        return head
    prefix, rest = head.split("[", 1)
    ranges, _, suffix = rest.partition("]")
    return prefix + ranges.split(",")[0].split("-")[0] + suffix


def slurm_port(job_id: str) -> int:
    """The coordinator port JAX itself derives from the job id (``JAX_COORDINATOR_PORT`` overrides it)."""
    return int(job_id) % 2**12 + (65535 - 2**12 + 1)


def cluster_from_flags(coordinator: str | None, num_processes: int | None, process_id: int | None,
                       timeout: int = 300, environ: Mapping[str, str] | None = None) -> Cluster:
    """The process group from the command line, else from SLURM's variables inside an ``srun`` step with more
    than one task, else a single process. Flags win over SLURM; ``--num-processes 1`` turns SLURM off."""
    environ = os.environ if environ is None else environ
    if coordinator is None and num_processes is None and process_id is None:
        tasks = environ.get("SLURM_STEP_NUM_TASKS") or environ.get("SLURM_NTASKS")
        if tasks and int(tasks) > 1 and "SLURM_PROCID" in environ and "SLURM_STEP_NODELIST" in environ:
            port = int(environ.get("JAX_COORDINATOR_PORT") or slurm_port(environ.get("SLURM_JOB_ID", "0")))
            host = slurm_first_host(environ["SLURM_STEP_NODELIST"])
            return _checked(Cluster(int(tasks), int(environ["SLURM_PROCID"]), f"{host}:{port}", timeout, "slurm"))
        return Cluster(timeout=timeout)
    n = 1 if num_processes is None else num_processes
    pid = 0 if process_id is None else process_id
    if n == 1 and pid == 0:
        return Cluster(timeout=timeout)
    if coordinator is None:
        raise DistributedError(f"--num-processes {n} needs --coordinator HOST:PORT (process 0's host and a free "
                               "port, the same on every process)")
    return _checked(Cluster(n, pid, coordinator, timeout, "flags"))


def _checked(c: Cluster) -> Cluster:
    if c.num_processes < 1 or not 0 <= c.process_id < c.num_processes:
        raise DistributedError(f"--process-id must be in 0..{c.num_processes - 1} (one per process), "
                               f"got {c.process_id}")
    if c.timeout < 1:
        raise DistributedError(f"the distributed timeout is >= 1 second, got {c.timeout}")
    parse_address(c.coordinator)
    return c


def add_distributed_args(p) -> None:
    """``--coordinator``, ``--num-processes``, ``--process-id``, ``--distributed-timeout`` on a parser."""
    g = p.add_argument_group("several processes or hosts (jax.distributed; under SLURM, read from srun's variables)")
    g.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                   help="process 0's host and a free port, the same on every process")
    g.add_argument("--num-processes", type=int, default=None, help="processes in all (default: 1, or SLURM's tasks)")
    g.add_argument("--process-id", type=int, default=None, help="this process, 0..N-1 (0 writes the run directory)")
    g.add_argument("--distributed-timeout", type=int, default=300, metavar="SECONDS",
                   help="how long to wait for every process to join (default: %(default)s)")


def cluster_from_args(args) -> Cluster:
    return cluster_from_flags(args.coordinator, args.num_processes, args.process_id, args.distributed_timeout)


def settings(args, skip: tuple[str, ...] = ()) -> dict:
    """A script's arguments as the processes must agree on them: without the per-process ones and ``skip``."""
    own = {"coordinator", "num_processes", "process_id", "distributed_timeout", *skip}
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in sorted(vars(args).items()) if k not in own}


# ---- joining


def _reachable(host: str, port: int, deadline: float) -> bool:
    while True:
        try:
            with socket.create_connection((host, port), timeout=max(0.2, min(2.0, deadline - time.monotonic()))):
                return True
        except OSError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.2)


def _port_free(port: int) -> bool:
    for family, addr in ((socket.AF_INET6, "::"), (socket.AF_INET, "0.0.0.0")):
        try:
            with socket.socket(family, socket.SOCK_STREAM) as s:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                s.bind((addr, port))
                return True
        except OSError as e:
            if family == socket.AF_INET6 and e.errno in (errno.EAFNOSUPPORT, errno.EADDRNOTAVAIL):  # no IPv6
                continue
            return False
    return False


def _fail_now(message: str) -> None:
    """One line on stderr and exit status 2, from any thread (used while JAX's runtime blocks the main one)."""
    print(f"{Path(sys.argv[0]).name}: error: {message}", file=sys.stderr, flush=True)
    os._exit(2)


def initialize(cluster: Cluster, *, grace: float = 5.0) -> None:
    """Join the process group (no-op for a single process); must run before the first JAX computation.

    A process other than 0 first waits (up to ``cluster.timeout``) until the coordinator's port answers, so an
    unreachable coordinator is a :class:`DistributedError`; then a watchdog ends the process with a one-line
    error if the others have not all joined by the timeout (JAX's own timeout, ``grace`` seconds later,
    aborts the process with a C++ stack trace)."""
    if cluster.num_processes == 1:
        return
    host, port = cluster.host_port
    deadline = time.monotonic() + cluster.timeout
    who = f"process {cluster.process_id} of {cluster.num_processes}"
    if cluster.process_id == 0:
        if not _port_free(port):
            raise DistributedError(f"{who}: port {port} is in use on this host; pick another --coordinator port")
    elif not _reachable(host, port, deadline):
        raise DistributedError(f"{who}: cannot reach the coordinator at {host}:{port} within {cluster.timeout} s "
                               "(is process 0 running on that host, with the same --coordinator, and is the port "
                               "open between the hosts?)")
    if jax.config.jax_cpu_collectives_implementation in (None, "", "none"):
        jax.config.update("jax_cpu_collectives_implementation", "gloo")  # cross-process collectives on CPU
    left = max(1.0, deadline - time.monotonic())
    watchdog = threading.Timer(left, _fail_now, (
        f"{who}: the {cluster.num_processes} processes did not all join at {host}:{port} within "
        f"{cluster.timeout} s (start the same command on every host, with --process-id 0..{cluster.num_processes - 1} "
        "and the same --coordinator and --num-processes)",))
    watchdog.daemon = True
    watchdog.start()
    try:
        jax.distributed.initialize(cluster.coordinator, cluster.num_processes, cluster.process_id,
                                   initialization_timeout=math.ceil(left + grace),
                                   shutdown_timeout_seconds=min(cluster.timeout, 300))
    except RuntimeError as e:
        if "must be called before" in str(e):
            raise DistributedError("jax.distributed must start before the first JAX computation, and something "
                                   "already ran one (a module-level jnp array in an imported module?)") from None
        raise
    finally:
        watchdog.cancel()


def start(args, log: Callable[[str], None] = print) -> Cluster:
    """:func:`initialize` from a script's arguments; each process says where it stands in one line."""
    cluster = cluster_from_args(args)
    initialize(cluster)
    if cluster.num_processes > 1:
        log(f"process {jax.process_index()} of {jax.process_count()} joined {cluster.coordinator} "
            f"({cluster.source}): {jax.local_device_count()} of {jax.device_count()} devices here"
            + ("; process 0 logs and writes the run directory" if jax.process_index() else ""))
    return cluster


# ---- working together


def process_count() -> int:
    return jax.process_count()


def is_lead() -> bool:
    return jax.process_index() == 0


def _bucket(n: int) -> int:
    return max(1024, 1 << (max(n, 1) - 1).bit_length())  # few shapes, so few compiled broadcasts


def broadcast_bytes(data: bytes | None) -> bytes:
    """The lead's ``data`` on every process (the others pass anything: it is ignored)."""
    if process_count() == 1:
        return data
    size = int(multihost_utils.broadcast_one_to_all(np.array([len(data) if is_lead() else 0], np.int32))[0])
    buf = np.zeros(_bucket(size), np.uint8)
    if is_lead():
        buf[:size] = np.frombuffer(data, np.uint8)
    return multihost_utils.broadcast_one_to_all(buf)[:size].tobytes()


def allgather_bytes(data: bytes) -> list[bytes]:
    """Every process's ``data``, in process order."""
    if process_count() == 1:
        return [data]
    sizes = multihost_utils.process_allgather(np.array([len(data)], np.int32), tiled=True)
    buf = np.zeros(_bucket(int(sizes.max())), np.uint8)
    buf[: len(data)] = np.frombuffer(data, np.uint8)
    rows = multihost_utils.process_allgather(buf)
    return [rows[i, : int(n)].tobytes() for i, n in enumerate(sizes)]


def _canonical(value) -> bytes:
    return json.dumps(value, sort_keys=True, default=str).encode()


def _differences(a, b, path: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b), key=str):
            out += _differences(a.get(k), b.get(k), f"{path}.{k}" if path else str(k))
        return out
    return [] if a == b else [f"{path or 'value'} ({json.dumps(b, default=str)} vs {json.dumps(a, default=str)})"]


def agree(value: Any, what: str) -> None:
    """Refuse to go on unless every process holds the same JSON-able ``value``: every process raises the same
    :class:`DistributedError`, naming the processes and fields that differ from process 0's."""
    if process_count() == 1:
        return
    mine = _canonical(value)
    digests = allgather_bytes(hashlib.sha256(mine).digest())
    if all(d == digests[0] for d in digests):
        return
    values = [json.loads(v) for v in allgather_bytes(mine)]
    parts = []
    for i, v in enumerate(values[1:], start=1):
        if v != values[0]:
            diff = _differences(values[0], v)
            parts.append(f"process {i} differs in {', '.join(diff[:4])}{' ...' if len(diff) > 4 else ''}")
    raise DistributedError(f"the processes disagree on {what}: {'; '.join(parts)} (process i's value vs process "
                           "0's); run the same command, with the same code and data, on every process")


def barrier(name: str) -> None:
    """Wait until every process gets here (a collective: no timeout of its own)."""
    if process_count() > 1:
        multihost_utils.sync_global_devices(name)


def on_lead(fn: Callable[[], Any], error: type[Exception] = DistributedError) -> Any:
    """Run ``fn`` on the lead only and return its JSON-able result on every process. Whatever it raises ends
    every process: the lead with its own exception, the others with ``error`` and the same message (so none is
    left waiting for the lead). ``fn`` must not run collectives (only the lead runs it)."""
    if process_count() == 1:
        return fn()
    out, caught = None, None
    if is_lead():
        try:
            out = {"ok": fn()}
        except BaseException as e:  # an interrupt too: the others must not wait for a lead that has gone
            caught, out = e, {"error": str(e) or type(e).__name__}
    msg = json.loads(broadcast_bytes(_canonical(out) if is_lead() else None))
    if "error" in msg:
        if caught is not None:
            raise caught
        raise error(msg["error"])
    return msg["ok"]


def broadcast_tree(tree, template=None):
    """The lead's pytree of arrays on every process, as numpy: restored into ``template``'s structure (the
    others' own tree of the same structure), or as nested dicts without one. Exact (bytes, not sums)."""
    if process_count() == 1:
        return jax.tree.map(np.asarray, tree)
    data = serialization.msgpack_serialize(serialization.to_state_dict(jax.device_get(tree))) if is_lead() else None
    state = serialization.msgpack_restore(broadcast_bytes(data))
    return state if template is None else serialization.from_state_dict(template, state)


def _identity(x):  # at module level: jit's cache keeps one compiled gather per tree of shapes
    return x


def to_host(tree):
    """Every leaf as a full numpy array on every process: global arrays spread over processes are gathered
    (all processes must call this together); local arrays are copied."""
    leaves, treedef = jax.tree.flatten(tree)
    spread = [i for i, x in enumerate(leaves) if isinstance(x, jax.Array) and not x.is_fully_addressable]
    if spread:
        everywhere = [NamedSharding(leaves[i].sharding.mesh, P()) if isinstance(leaves[i].sharding, NamedSharding)
                      else NamedSharding(Mesh(np.asarray(jax.devices()), ("all",)), P()) for i in spread]
        gathered = jax.jit(_identity, out_shardings=everywhere)([leaves[i] for i in spread])
        for i, x in zip(spread, gathered):
            leaves[i] = x.addressable_data(0)
    return jax.tree.unflatten(treedef, [np.asarray(x) for x in leaves])


def global_array(x, sharding: NamedSharding) -> jax.Array:
    """A host array (the same on every process) placed with ``sharding`` over the devices of all processes."""
    if sharding.is_fully_addressable:
        return jax.device_put(x, sharding)
    x = np.asarray(x)
    return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])


# ------------------------------------------------------------------------------------------ coordinators

class LocalCoordinator:
    """One process: nothing to agree on or broadcast; the lead is this process."""

    processes, lead = 1, True

    def agree(self, value: Any, what: str) -> None:
        pass

    def on_lead(self, fn: Callable[[], Any], error: type[Exception] = DistributedError) -> Any:
        return fn()

    def broadcast(self, tree, template=None):
        return jax.tree.map(np.asarray, tree)

    def to_host(self, tree):
        return to_host(tree)


class JaxCoordinator(LocalCoordinator):
    """The processes of a ``jax.distributed`` run: :func:`agree`, :func:`on_lead`, :func:`broadcast_tree` and
    :func:`to_host` over all of them."""

    def __init__(self):
        self.processes, self.lead = process_count(), is_lead()

    def agree(self, value: Any, what: str) -> None:
        agree(value, what)

    def on_lead(self, fn: Callable[[], Any], error: type[Exception] = DistributedError) -> Any:
        return on_lead(fn, error)

    def broadcast(self, tree, template=None):
        return broadcast_tree(tree, template)


def coordinator() -> LocalCoordinator:
    """The coordinator of this process: :class:`LocalCoordinator` alone, :class:`JaxCoordinator` in a
    ``jax.distributed`` run."""
    return LocalCoordinator() if process_count() == 1 else JaxCoordinator()
