"""Which tables, code blocks and figures of the built site are wider than the page's content column, in a real
browser at a given window width; optionally a screenshot of every page.

Needs Playwright's Python package and a Chromium (``pip install playwright``; Debian's ``chromium`` package,
or ``playwright install chromium``), which the project does not depend on::

    python docs/check_widths.py docs/_build/html --width 1280 --chromium /usr/bin/chromium --shots /tmp/shots

Exits 1, listing each one, when a table, figure or formula is wider than the column; a code block wider than
the column scrolls within it, and is listed without counting.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

# Per table, figure, code block and formula of the article: its kind, its text's start, its width and the
# column's. A few pixels over the column are margins, not overflow.
PROBE = """() => {
  const article = document.querySelector('article') || document.body;
  const column = article.getBoundingClientRect().width;
  const out = [];
  for (const el of article.querySelectorAll('table, pre, img, .math')) {
    const width = Math.max(el.getBoundingClientRect().width, el.scrollWidth);
    if (width > column + 4) out.push({kind: el.tagName.toLowerCase(), width: Math.round(width),
                                      column: Math.round(column),
                                      text: (el.innerText || el.alt || '').replace(/\\s+/g, ' ').slice(0, 60)});
  }
  return out;
}"""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("site", type=Path, help="the built site, e.g. docs/_build/html")
    ap.add_argument("--width", type=int, default=1280, help="the browser window's width in CSS pixels")
    ap.add_argument("--chromium", default=None, help="a Chromium executable (default: Playwright's own)")
    ap.add_argument("--shots", type=Path, default=None, help="write a full-page screenshot of each page here")
    args = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright

    pages = sorted(p for p in args.site.rglob("*.html")
                   if not any(part.startswith("_") for part in p.relative_to(args.site).parts[:-1])
                   and p.name not in ("genindex.html", "search.html", "py-modindex.html"))
    wide = 0
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=args.chromium, args=[
            "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--no-first-run"])
        page = browser.new_page(viewport={"width": args.width, "height": 900})
        for path in pages:
            name = str(path.relative_to(args.site))
            page.goto(path.resolve().as_uri())
            for item in page.evaluate(PROBE):
                code = item["kind"] == "pre"  # a code block scrolls within the column; reported, not counted
                wide += not code
                print(f"{name}: {'code scrolls' if code else 'WIDER'}: {item['kind']} {item['width']} px in a "
                      f"{item['column']} px column: {item['text']!r}")
            if args.shots is not None:
                shot = args.shots / (name.replace("/", "__").removesuffix(".html") + ".png")
                shot.parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(shot), full_page=True)
        browser.close()
    print(f"{len(pages)} pages at {args.width} px: {wide} element(s) wider than the content column")
    return 1 if wide else 0


if __name__ == "__main__":
    sys.exit(main())
