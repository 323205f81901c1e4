"""Meshcat pages in a real headless browser (Debian's chromium driven by Playwright), to
check what a person would see: the scene tree of a static page and a screenshot.

The flags are the ones that render WebGL2 through SwiftShader on a machine without a
GPU; every step has a timeout, because a headless browser can hang.
"""

from __future__ import annotations

import shutil
from contextlib import contextmanager
from pathlib import Path

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                 "--use-gl=angle", "--use-angle=swiftshader", "--disable-dev-shm-usage",
                 "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--window-size=1280,800"]
READY = ("window.viewer && viewer.scene_tree && viewer.scene_tree.children.drake"
         " && viewer.animator && viewer.animator.duration > 0")
_SCENE_PATHS = """() => {
  const out = [];
  const walk = (node, path) => {
    for (const [name, child] of Object.entries(node.children)) {
      out.push(path + "/" + name); walk(child, path + "/" + name);
    }
  };
  walk(viewer.scene_tree, ""); return out;
}"""


def chromium_path() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def browser_available() -> str | None:
    """None when a browser test can run, else why not."""
    if chromium_path() is None:
        return "Debian's chromium is not installed (apt-get install chromium)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed (pip install playwright)"
    return None


@contextmanager
def meshcat_page(html: str | Path, timeout_s: float = 60.0):
    """A Playwright page showing the static Meshcat file ``html``, once its scene and
    recording are loaded."""
    from playwright.sync_api import sync_playwright

    # Playwright gives every launch a fresh, temporary profile of its own.
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium_path(), headless=True,
                                    args=CHROMIUM_ARGS, timeout=timeout_s * 1000)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.set_default_timeout(timeout_s * 1000)
            page.goto(Path(html).resolve().as_uri())
            page.wait_for_function(READY)
            yield page
        finally:
            browser.close()


def scene_paths(page) -> list[str]:
    """Every path of the page's Meshcat scene tree, e.g. /drake/visualizer/yumi/..."""
    return page.evaluate(_SCENE_PATHS)


def seek(page, t: float) -> None:
    """Pause the recording and show time ``t`` (clamped to the recording)."""
    page.evaluate(f"() => {{ viewer.animator.pause(); viewer.animator.seek({t}); }}")
    page.wait_for_timeout(300)


def screenshot(page, png: str | Path) -> Path:
    Path(png).parent.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(png))
    return Path(png)
