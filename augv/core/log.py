"""Key-value log events through structlog: the core and the drivers only get loggers here;
the process decides where events go and in what form (:mod:`augv.app.log`)."""

from __future__ import annotations

import structlog


def get_logger(name: str, **context: object) -> structlog.typing.FilteringBoundLogger:
    return structlog.get_logger(name, **context)
