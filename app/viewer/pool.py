"""``ViewerPool``: one viser server per opened rollout, so two rollouts play side by side.

A viser server shows one scene to every browser connected to it, and its client says nothing about which
rollout a tab wants, so a rollout of its own needs a port of its own. The pool opens a
:class:`~app.viewer.session.ViewerSession` per rollout on the first free port from the configured one, keeps at
most ``max_viewers`` of them (each holds a server thread and its scene), and when full reuses the one opened
least recently: that tab then shows the newly opened rollout, as the single shared viewer always did.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Hashable

from app.viewer.session import ViewerSession
from core import PolicyRollout


class ViewerPool:
    """Viewers keyed by rollout, least recently opened first.

    Args:
        host: interface every viewer binds (loopback: viser has no token check).
        port: the first viewer's requested port (0: any free one); viser moves on past taken ones.
        max_viewers: most viewers alive at once.
    """

    def __init__(self, *, host: str = "127.0.0.1", port: int = 8081, max_viewers: int = 4) -> None:
        if max_viewers < 1:
            raise ValueError(f"max_viewers must be at least 1, got {max_viewers}")
        self.host = host
        self.port = port
        self.max_viewers = max_viewers
        self._lock = threading.Lock()
        self._viewers: OrderedDict[Hashable, ViewerSession] = OrderedDict()
        self._closed = False

    def open(self, key: Hashable, data: PolicyRollout, *, title: str = "") -> ViewerSession:
        """The viewer playing ``data`` (the one already open for ``key``, else a new or reused one)."""
        with self._lock:
            if self._closed:
                raise RuntimeError("the viewer pool is closed")
            viewer = self._viewers.pop(key, None)
            if viewer is None:
                if len(self._viewers) >= self.max_viewers:
                    _, viewer = self._viewers.popitem(last=False)
                else:
                    viewer = ViewerSession(host=self.host, port=self.port)
            self._viewers[key] = viewer
        viewer.load(data, title=title, key=key)
        return viewer

    def get(self, key: Hashable) -> ViewerSession | None:
        """The viewer showing ``key``, if one is open."""
        with self._lock:
            return self._viewers.get(key)

    @property
    def viewers(self) -> list[ViewerSession]:
        """The open viewers, least recently opened first."""
        with self._lock:
            return list(self._viewers.values())

    def close(self) -> None:
        """Stop every viewer (their ports are free afterwards); later opens raise."""
        with self._lock:
            self._closed = True
            viewers = list(self._viewers.values())
            self._viewers.clear()
        for viewer in viewers:
            viewer.close()
