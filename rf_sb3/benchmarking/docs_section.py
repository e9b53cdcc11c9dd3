"""Replace one ``### <title>`` subsection of a markdown document, leaving the rest as it is."""

from __future__ import annotations

import os
import re
from pathlib import Path

from rf_sb3.io.atomic import atomic_path


def write_subsection(path: str | os.PathLike, title: str, body: str, section: str) -> None:
    """Replace (or add) ``### title`` inside ``section`` (e.g. ``## Policy``) of the markdown file
    ``path``, atomically; a missing file or section is created.

    :param path: the markdown file (e.g. ``docs/benchmarks.md``)
    :param title: the subsection's title, without the leading ``### ``
    :param body: the subsection's text below its title
    :param section: the ``## `` heading line the subsection belongs under
    """
    path = Path(path)
    text = path.read_text() if path.exists() else "# Benchmarks\n"
    block = f"### {title}\n\n{body.strip()}\n"
    sec = re.search(rf"^{re.escape(section)}\s*$", text, flags=re.M)
    if sec is None:
        text = text.rstrip("\n") + f"\n\n{section}\n\n{block}"
    else:
        nxt = re.search(r"^## ", text[sec.end() :], flags=re.M)
        end = sec.end() + nxt.start() if nxt else len(text)
        part = text[sec.end() : end]
        sub = re.search(rf"^### {re.escape(title)}\s*$", part, flags=re.M)
        if sub is None:
            part = part.rstrip("\n") + f"\n\n{block}"
        else:
            after = re.search(r"^###? ", part[sub.end() :], flags=re.M)
            stop = sub.end() + after.start() if after else len(part)
            part = part[: sub.start()] + block + ("\n" if after else "") + part[stop:]
        text = text[: sec.end()] + part.rstrip("\n") + ("\n\n" + text[end:] if nxt else "\n")
    with atomic_path(path) as tmp:
        tmp.write_text(text)
