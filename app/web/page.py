"""The page a browser tab gets: viser's own built client with our input script injected.

The client is read from the installed viser package (``viser/client/build/index.html``), so the
client and the server version always match (viser refuses a mismatch). viser 1.1 ships it as
one self-contained file. Our ``<script>`` goes first in ``<head>``: it runs before viser's
module, gives the tab its own random id and puts it in the page path (``/session/<tab>``),
which is the URL the viser client then opens its websocket to, so the server knows which tab a
viser connection belongs to.
"""

from __future__ import annotations

import functools
import html
from importlib.resources import files
from pathlib import Path

import viser

#: Folder of our static files (input script, styles), served under ``/static/``.
WEB_ASSETS = Path(__file__).resolve().parents[2] / "web_assets"
#: Files under WEB_ASSETS the server may serve (nothing else is reachable).
STATIC_FILES = {
    "iagf_input.js": "application/javascript",
    "iagf_page.css": "text/css; charset=utf-8",
}


@functools.cache
def viser_client_html() -> str:
    """The installed viser package's built client page."""
    path = files("viser") / "client" / "build" / "index.html"
    return path.read_text(encoding="utf-8")


def render_page(*, title: str, page: str = "free-play", script_attrs: dict[str, str] | None = None,
                extra_head: str = "") -> str:
    """viser's client page with our stylesheet and input script injected first in ``<head>``.

    ``page`` names the app page (``free-play`` now; the study pages later) and is handed to
    the script as ``data-page``. ``script_attrs`` become more ``data-*`` attributes of the
    input script (a study page passes its server-assigned ``tab`` and ``base`` path);
    ``extra_head`` is more markup injected after it (the study page's own scripts).
    """
    base = viser_client_html()
    head = "<head>"
    if head not in base:
        raise RuntimeError(f"viser {viser.__version__} client page has no <head>; cannot inject")
    attrs = "".join(f' data-{html.escape(k)}="{html.escape(v)}"'
                    for k, v in (script_attrs or {}).items())
    injected = (
        f'<link rel="stylesheet" href="/static/iagf_page.css">'
        f'<script src="/static/iagf_input.js" data-page="{html.escape(page)}"{attrs}></script>'
        f"{extra_head}"
    )
    out = base.replace(head, head + injected, 1)
    return out.replace("<title>Viser</title>", f"<title>{html.escape(title)}</title>", 1)
