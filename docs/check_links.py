"""Check every link inside the built site: relative targets exist, and so do their anchors."""

from __future__ import annotations

import sys
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit


class _Links(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.links: list[str] = []
        self.ids: set[str] = set()

    def handle_starttag(self, tag: str, attrs: list) -> None:
        d = dict(attrs)
        if "id" in d:
            self.ids.add(d["id"])
        if tag == "a" and "name" in d:
            self.ids.add(d["name"])
        for key in ("href", "src"):
            if key in d and d[key] is not None:
                self.links.append(d[key])


def main(root: Path) -> int:
    pages: dict[Path, _Links] = {}
    for html in root.rglob("*.html"):
        p = _Links()
        p.feed(html.read_text(encoding="utf-8"))
        pages[html.resolve()] = p
    bad = []
    for page, parsed in pages.items():
        for link in parsed.links:
            parts = urlsplit(link)
            if parts.scheme or parts.netloc or link.startswith(("mailto:", "javascript:")):
                continue  # outside the site
            target = (page.parent / unquote(parts.path)).resolve() if parts.path else page
            if target.is_dir():
                target = target / "index.html"
            if not target.exists():
                bad.append(f"{page.relative_to(root.resolve())}: {link} (no such file)")
                continue
            if parts.fragment and target.suffix == ".html":
                ids = pages[target].ids if target in pages else set()
                if unquote(parts.fragment) not in ids:
                    bad.append(f"{page.relative_to(root.resolve())}: {link} (no such anchor)")
    for b in bad:
        print(b)
    print(f"checked {sum(len(p.links) for p in pages.values())} links in {len(pages)} pages: {len(bad)} broken")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1] if len(sys.argv) > 1 else "docs/_build/html")))
