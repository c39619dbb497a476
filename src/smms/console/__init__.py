r"""The operator console: a local web page that shows the master and the slaves of a run and
sends the operator's actions (issue 13; docs/console.md).

=====================  ==========================================================================
object                 role
=====================  ==========================================================================
``ConsoleServer``      the page, its assets, ``/api/meta``, ``/api/series``, ``/api/events``
                       (Server-Sent Events), ``/api/command``; token-protected, 127.0.0.1 only
``Feed``               a data source: ``meta()``, ``series()`` (replay), ``snapshot()`` (live)
``ReplayFeed``         a finished run (:class:`smms.result.Result`)
``LiveFeed``           a running ``smms live`` over Zenoh (``smms.console.live``)
``Commands``           the operator's actions published on ``smms/<run>/ctl/op/<cmd>``
``CommandReceiver``    what a node uses to authenticate and validate them
=====================  ==========================================================================
"""

from smms.console.commands import CommandError, CommandReceiver, Commands
from smms.console.feeds import Feed, ReplayFeed
from smms.console.server import ConsoleServer

__all__ = ["CommandError", "CommandReceiver", "Commands", "ConsoleServer", "Feed", "LiveFeed",
           "ReplayFeed"]


def __getattr__(name: str):
    if name == "LiveFeed":  # imports smms.live (Zenoh is an optional extra)
        from smms.console.live import LiveFeed

        return LiveFeed
    raise AttributeError(name)
