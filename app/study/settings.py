"""Study mode's settings: the server's study (``iagf-sa serve --db …``), checked when made."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class StudySettings:
    """Study mode of the server (``iagf-sa serve --db …``).

    db: SQLite file or SQLAlchemy URL; researcher_token: the dashboard's credential (≥ 16
    characters; never logged, never in ``repr``); output_dir: MCAP recordings, exports and the
    analysis; config: the protocol for a new study (an existing study in ``db`` keeps its own);
    policy: the robot's policies ("act", the paper's learned ones, or "analytic").
    """

    db: str
    researcher_token: str = field(repr=False)
    output_dir: str
    config: Any = None  # participants.study.StudyConfig | None
    policy: str = "act"
    #: Serve free play (its method selector, the researcher panel) beside the study; off:
    #: participants reach only the study pages.
    free_play: bool = False
    #: Gamepad rumble in trials, the same rule for every method
    #: (:func:`app.study.snapshot.motion_rumble`); off: no rumble at all (the paper's protocol
    #: has no haptic channel).
    rumble: bool = False
    #: Scheme and host participants' links start with (``serve --public-url``), e.g.
    #: ``https://study.example.org``; None: the address the dashboard is opened at.
    public_url: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.researcher_token, str) or len(self.researcher_token) < 16:
            raise ValueError("the researcher token must be at least 16 characters")
        if not self.db:
            raise ValueError("the study database (db) must be a path or SQLAlchemy URL")
        if not self.output_dir:
            raise ValueError("the study output_dir must be a folder path")
        if self.public_url is not None:
            object.__setattr__(self, "public_url", check_public_url(self.public_url))


def check_public_url(url: str) -> str:
    """``url`` as a link base (no trailing slash): http(s), a host, no query or fragment;
    raises ValueError naming ``public_url`` and what is wrong."""
    from urllib.parse import urlsplit

    u = urlsplit(url.strip()) if isinstance(url, str) else None
    if u is None or u.scheme not in ("http", "https") or not u.hostname:
        raise ValueError(f"public_url must be an http:// or https:// address with a host, got {url!r}")
    if u.query or u.fragment or u.username or u.password:
        raise ValueError(f"public_url must be scheme://host[:port][/path] only, got {url!r}")
    try:
        u.port  # noqa: B018  (raises on a bad port)
    except ValueError as exc:
        raise ValueError(f"public_url has a bad port: {exc}") from None
    return url.strip().rstrip("/")


__all__ = ["StudySettings", "check_public_url"]
