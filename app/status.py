"""Status messages as each browser's own short list of notifications.

A message for everyone (a reset, a saved recording, a refused value) goes to
every browser connected at the time; a message for one browser (its
screenshot failed) goes to that one only. Each browser keeps at most
:data:`MAX_MESSAGES`: the oldest is removed when one more arrives. Each has a
close button (dismissing it on one browser leaves the others' alone);
information closes by itself after :data:`INFO_SECONDS`, a warning (text
starting with ⚠) stays until dismissed or pushed out.
"""

from __future__ import annotations

import logging
import re
import threading
from collections import deque
from typing import Any, Deque, Dict, Optional

__all__ = ["StatusBoard", "MAX_MESSAGES", "INFO_SECONDS", "plain"]

log = logging.getLogger("continuum.app")

#: Messages a browser shows at once.
MAX_MESSAGES = 3
#: Seconds before an information message closes by itself.
INFO_SECONDS = 12.0
#: Longest message body (characters); longer ones are cut.
MAX_CHARS = 300

_WARNING = "⚠"


def plain(text: str) -> str:
    """``text`` without markdown emphasis and code marks, at most MAX_CHARS long."""
    out = re.sub(r"[*`]", "", str(text)).strip()
    return out if len(out) <= MAX_CHARS else out[: MAX_CHARS - 3] + "..."


class StatusBoard:
    """The status lists of the browsers of ``server`` (anything with
    ``get_clients()`` and ``on_client_disconnect``; a client is anything with
    ``client_id`` and ``add_notification``)."""

    def __init__(self, server: Any, max_messages: int = MAX_MESSAGES):
        self.max_messages = int(max_messages)
        self._server = server
        self._lists: Dict[int, Deque[Any]] = {}
        self._lock = threading.Lock()
        #: The last messages, to every browser or one (for the log and tests).
        self.recent: Deque[str] = deque(maxlen=20)
        server.on_client_disconnect(self._forget)

    def post(self, text: str, client: Optional[Any] = None) -> None:
        """Show ``text`` to ``client``, or (None) to every connected browser."""
        body = plain(text)
        self.recent.append(body)
        clients = list(self._server.get_clients().values()) if client is None else [client]
        for c in clients:
            try:
                self._show(c, body)
            except Exception:  # a browser that just left
                log.debug("status message to client %s failed", getattr(c, "client_id", "?"), exc_info=True)

    def shown(self, client_id: int) -> int:
        """How many messages browser ``client_id`` has been left with (dismissed ones count until pushed out)."""
        with self._lock:
            return len(self._lists.get(client_id, ()))

    def text(self) -> str:
        """The recent messages, one per line."""
        return "\n".join(self.recent)

    def _show(self, client: Any, body: str) -> None:
        warning = body.startswith(_WARNING)
        title = "Warning" if warning else "continuum"
        if warning:
            body = body[len(_WARNING) :].strip()
        with self._lock:
            shown = self._lists.setdefault(client.client_id, deque())
            while len(shown) >= self.max_messages:
                _remove(shown.popleft())
            shown.append(
                client.add_notification(
                    title,
                    body,
                    with_close_button=True,
                    auto_close_seconds=None if warning else INFO_SECONDS,
                    color="red" if warning else None,
                )
            )

    def _forget(self, client: Any) -> None:
        with self._lock:
            self._lists.pop(int(getattr(client, "client_id", -1)), None)


def _remove(handle: Any) -> None:
    """Remove a notification (closed already, by its button or its timer: nothing to do)."""
    try:
        if not getattr(getattr(handle, "_impl", None), "removed", False):
            handle.remove()
    except Exception:
        log.debug("removing a status message failed", exc_info=True)
