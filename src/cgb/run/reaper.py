"""Processes a method leaves behind end with the run.

A method may start processes (``subprocess.Popen``, ``os.fork``, a pool of its
own) and not stop them. Left running, they hold the run's stdout and stderr
open, so whoever reads ``cgb run``'s output (a pipe, ``subprocess.run``, CI)
waits for them long after the run ended. Two mechanisms end them:

- a worker process (``LocalExecutor``) leads a process group of its own
  (``lead_group``), which every process a method starts joins unless it
  makes a session of its own; a worker that stops ends its children and
  their descendants (``end_children``: new sessions too), the executor ends
  the group with the worker (``end_group``: also when the worker crashed),
  and a worker whose parent died ends its children and its group itself;
- in-process runs (``--workers 0``, ``cgb.evaluate``) note this process's
  children when the run starts (``ChildReaper``) and, when it ends, stop the
  children started since, with all their descendants.

In-process runs read the process tree from ``/proc`` (Linux); elsewhere they
leave such processes be. A process that makes a session of its own and
leaves its parent (a daemon) is out of both reaches.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path


def lead_group() -> None:
    """Make this process the leader of a new process group (its children join it)."""
    try:
        os.setpgid(0, 0)
    except (AttributeError, OSError):  # not POSIX, or already a session leader
        pass


def end_group(pgid: int) -> None:
    """SIGKILL every process of group ``pgid`` (nothing when there is none)."""
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (AttributeError, OSError):  # gone already, or not POSIX
        pass


def end_own_group() -> None:
    """SIGKILL this process's group, itself included, when it leads one (a worker whose parent died)."""
    if hasattr(os, "getpgrp") and os.getpgrp() == os.getpid():
        end_group(os.getpid())


def _parents() -> dict[int, int]:
    """pid -> parent pid of every process this user can see (Linux ``/proc``; {} elsewhere)."""
    out = {}
    for d in Path("/proc").glob("[0-9]*"):
        try:
            stat = (d / "stat").read_text()
            out[int(d.name)] = int(stat[stat.rindex(")") + 2:].split()[1])
        except (OSError, ValueError, IndexError):  # exited meanwhile
            continue
    return out


def children(pid: int | None = None) -> set[int]:
    """The direct children of ``pid`` (default: this process)."""
    pid = os.getpid() if pid is None else pid
    return {p for p, pp in _parents().items() if pp == pid}


def descendants(roots: set[int]) -> set[int]:
    """``roots`` and every process below them."""
    parents = _parents()
    out, todo = set(), list(roots)
    while todo:
        p = todo.pop()
        if p not in out:
            out.add(p)
            todo.extend(c for c, pp in parents.items() if pp == p)
    return out


def end_tree(roots: set[int]) -> None:
    """SIGKILL ``roots`` (children of this process), every process below them and the process groups
    they lead, then reap the roots (a ``Popen`` still holding one finds it already gone)."""
    for p in sorted(descendants(roots)):
        try:
            if os.getpgid(p) == p:  # a group leader (a new session): its group too
                end_group(p)
            os.kill(p, signal.SIGKILL)
        except OSError:
            pass
    for p in roots:
        try:
            os.waitpid(p, os.WNOHANG)
        except OSError:
            pass


def end_children() -> None:
    """End every child of this process with its descendants (a worker's last act)."""
    end_tree(children())


class ChildReaper:
    """``with ChildReaper():`` ends the children this process starts inside the block, and their
    descendants (SIGKILL), when the block ends."""

    def __enter__(self) -> ChildReaper:
        self.before = children()
        return self

    def __exit__(self, *exc: object) -> None:
        new = children() - self.before
        if new:
            end_tree(new)
