"""Notebook 09's playground in a real browser: JupyterLab + headless Chromium driven by Playwright.

nbval (``pytest`` on ``notebooks/``) runs notebook 09 with a dummy comm, so it cannot tell whether
the widgets actually render in JupyterLab, nor whether typing into the prompt box reaches the
kernel. This test does what a student does: it starts JupyterLab on a free loopback port with a
token, opens the notebook in Debian's ``chromium`` (Playwright's Python package drives it through
``executable_path``; no browser is downloaded), runs all cells, and then checks

* every code cell ran and none produced an error (read from the saved ``.ipynb`` on disk, and
  from the page);
* the widgets rendered: no "Loading widget" / "Error displaying widget" placeholder, the prompt
  box and the playground's figure are on the page;
* typing a new prompt into the text box (Enter) re-draws the figure: its picture changes, and the
  kernel's figure title becomes the new prompt (asked of the kernel after the browser typed it).

A screenshot is saved under the test's temporary folder (path printed; ``pytest -s`` shows it).

Skipped, with the reason, only where no Chromium executable can be found (``apt-get install
chromium``, which ``.ci/run`` does when it runs as root). Set ``OPENESS_CHROMIUM`` to use another
Chromium build.
"""
from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import nbformat
import pytest

pytestmark = pytest.mark.clients   # drives a real client: pytest -m "not clients" leaves it out

REPO = Path(__file__).resolve().parents[2]
NOTEBOOK = REPO / "notebooks" / "09_open_vocabulary_playground.ipynb"
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run"]
NEW_PROMPT = "red car"
SERVER_START_S = 120
APP_LOAD_S = 180  # JupyterLab's page script loading and starting its plugins; slow on a busy core
RUN_ALL_S = 600   # notebook 09 takes well under 90 s alone; a shared 1-core machine is slower
WIDGET_S = 180    # a widget view rendering, or the figure re-drawn after a new prompt, on a busy core


def _chromium() -> str | None:
    """The Chromium executable: $OPENESS_CHROMIUM, /usr/bin/chromium (Debian), or one on PATH."""
    for candidate in (os.environ.get("OPENESS_CHROMIUM"), "/usr/bin/chromium", shutil.which("chromium"),
                      shutil.which("chromium-browser")):
        if candidate and Path(candidate).is_file() and os.access(candidate, os.X_OK):
            return candidate
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for_server(url: str, proc: subprocess.Popen, log: Path) -> None:
    deadline = time.monotonic() + SERVER_START_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"JupyterLab exited with code {proc.returncode}:\n{log.read_text()[-3000:]}")
        try:
            with urllib.request.urlopen(url, timeout=5) as r:
                if r.status == 200:
                    return
        except OSError:
            pass
        time.sleep(0.5)
    raise RuntimeError(f"JupyterLab did not answer {url} within {SERVER_START_S} s:\n{log.read_text()[-3000:]}")


@pytest.fixture()
def chromium():
    """The Chromium executable, or a skip saying how to install it (checked before JupyterLab starts)."""
    path = _chromium()
    if path is None:
        pytest.skip("no Chromium executable found (looked at $OPENESS_CHROMIUM, /usr/bin/chromium, PATH); "
                    "install it with `apt-get install chromium` (.ci/run does when run as root)")
    return path


@pytest.fixture()
def jupyterlab(chromium, tmp_path):
    """A JupyterLab server on a free loopback port, serving a copy of notebook 09; yields (url, token, dir)."""
    work = tmp_path / "lab"
    work.mkdir()
    shutil.copy(NOTEBOOK, work / NOTEBOOK.name)
    port, token = _free_port(), os.urandom(16).hex()
    jupyter_dirs = {name: tmp_path / name for name in ("config", "runtime", "settings", "workspaces")}
    for d in jupyter_dirs.values():
        d.mkdir()
    # no "Would you like to get notified about official Jupyter news?" toast over the page
    (jupyter_dirs["config"] / "labconfig").mkdir()
    (jupyter_dirs["config"] / "labconfig" / "page_config.json").write_text(
        json.dumps({"disabledExtensions": {"@jupyterlab/apputils-extension:announcements": True}}))
    env = dict(os.environ, JUPYTER_CONFIG_DIR=str(jupyter_dirs["config"]),
               JUPYTER_RUNTIME_DIR=str(jupyter_dirs["runtime"]),
               JUPYTERLAB_SETTINGS_DIR=str(jupyter_dirs["settings"]),
               JUPYTERLAB_WORKSPACES_DIR=str(jupyter_dirs["workspaces"]),
               MPLBACKEND="module://matplotlib_inline.backend_inline")
    log = tmp_path / "jupyterlab.log"
    cmd = [sys.executable, "-m", "jupyterlab", "--no-browser", "--ip=127.0.0.1", f"--port={port}",
           "--ServerApp.port_retries=0", "--allow-root", f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={work}",
           "--LabApp.expose_app_in_browser=True",   # window.jupyterapp: run commands, read the model
           "--LabApp.news_url=", "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"]
    with open(log, "w") as log_file:
        proc = subprocess.Popen(cmd, cwd=work, env=env, stdout=log_file, stderr=subprocess.STDOUT)
    try:
        _wait_for_server(f"http://127.0.0.1:{port}/api/status?token={token}", proc, log)
        yield f"http://127.0.0.1:{port}", token, work
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


# JavaScript run in the page through the exposed JupyterLab app ------------------------------------
# The page's "load" event comes before JupyterLab has started its plugins: window.jupyterapp (and
# its shell) appear only later, so the scripts below run only once _APP_READY holds. The polled
# _NOTEBOOK_STATE still answers null, rather than throwing, while the app or the notebook panel is not there.
_APP_READY = "() => !!(window.jupyterapp && window.jupyterapp.shell)"

_NOTEBOOK_STATE = """() => {
  if (!window.jupyterapp || !window.jupyterapp.shell) return null;
  const panel = window.jupyterapp.shell.currentWidget;
  if (!panel || !panel.content || !panel.content.model || !panel.sessionContext) return null;
  const cells = panel.content.model.cells;
  let code = 0, done = 0, errors = [];
  for (let i = 0; i < cells.length; i++) {
    const c = cells.get(i);
    if (c.type !== 'code') continue;
    code += 1;
    if (c.executionCount !== null && c.executionCount !== undefined) done += 1;
    for (const o of c.outputs.toJSON()) {
      if (o.output_type === 'error') errors.push(`cell ${i}: ${o.ename}: ${o.evalue}`);
    }
  }
  const kernel = panel.sessionContext.session && panel.sessionContext.session.kernel;
  return {code, done, errors, status: kernel ? kernel.status : 'none'};
}"""

_ASK_KERNEL = """async (code) => {
  const panel = window.jupyterapp.shell.currentWidget;
  const kernel = panel && panel.sessionContext && panel.sessionContext.session && panel.sessionContext.session.kernel;
  if (!kernel) throw new Error('the current widget has no kernel to ask');
  let text = '';
  const future = kernel.requestExecute({code, silent: false, store_history: false});
  future.onIOPub = (msg) => {
    if (msg.header.msg_type === 'stream') text += msg.content.text;
    if (msg.header.msg_type === 'error') text += 'ERROR ' + msg.content.ename + ': ' + msg.content.evalue;
  };
  await future.done;
  return text;
}"""

# Saves the notebook and answers whether the model is clean afterwards. The command's promise
# resolves once the server has written the file (atomically), so no fixed pause is needed after it.
_SAVE = """async () => {
  await window.jupyterapp.commands.execute('docmanager:save');
  const panel = window.jupyterapp.shell.currentWidget;
  return !!(panel && panel.context && !panel.context.model.dirty);
}"""

_TITLES = ("import json as _json; print(_json.dumps([ax.get_title() for ax in playground.last['axes']]))")


def _wait_until(page, predicate, timeout_s: float, what: str, poll_s: float = 1.0):
    deadline = time.monotonic() + timeout_s
    value = None
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        page.wait_for_timeout(poll_s * 1000)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what} (last: {value})")


def test_playground_renders_and_reacts_in_chromium(chromium, jupyterlab, tmp_path):
    # imported here, not at the top, so that a machine without Chromium skips before needing it
    from playwright.sync_api import sync_playwright  # environment.txt pins playwright

    base, token, work = jupyterlab
    page_errors, console_errors = [], []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, headless=True, args=CHROMIUM_FLAGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.on("pageerror", lambda err: page_errors.append(str(err)))
            page.on("console", lambda msg: console_errors.append(msg.text) if msg.type == "error" else None)
            page.goto(f"{base}/lab/tree/{NOTEBOOK.name}?token={token}", timeout=120_000)
            # "load" fired, but JupyterLab may not have started yet: wait for its app and shell
            page.wait_for_function(_APP_READY, timeout=APP_LOAD_S * 1000)

            # the notebook is open and its kernel is idle
            _wait_until(page, lambda: (s := page.evaluate(_NOTEBOOK_STATE)) and s["status"] == "idle" and s,
                        180, "the notebook's kernel to start")
            page.evaluate("() => window.jupyterapp.commands.execute('notebook:run-all-cells')")
            state = _wait_until(
                page, lambda: (s := page.evaluate(_NOTEBOOK_STATE)) and (
                    s["errors"] or (s["done"] == s["code"] and s["status"] == "idle")) and s,
                RUN_ALL_S, "all cells to run")
            assert not state["errors"], f"cells raised: {state['errors']}"
            assert state["done"] == state["code"] > 0

            # the playground widget rendered (not a placeholder) with its prompt box and figure
            prompt_box = page.locator(".widget-text input[type='text']").first
            prompt_box.scroll_into_view_if_needed(timeout=WIDGET_S * 1000)
            _wait_until(page, lambda: page.locator(".widget-output img").count() > 0, WIDGET_S,
                        "the playground's figure inside its Output widget")
            body = page.inner_text("body")
            for placeholder in ("Loading widget", "Error displaying widget"):
                assert placeholder not in body, f"a widget did not render: page shows {placeholder!r}"
            assert prompt_box.input_value() == "vehicle"   # the notebook's make_playground(prompt=...)
            before_png = page.locator(".widget-output img").first.get_attribute("src")
            titles_before = json.loads(page.evaluate(_ASK_KERNEL, _TITLES))
            assert 'similarity: "vehicle"' in titles_before, titles_before

            # type a prompt as a student would; Enter sends it (continuous_update=False)
            prompt_box.fill(NEW_PROMPT)
            prompt_box.press("Enter")
            _wait_until(page, lambda: (img := page.locator(".widget-output img")).count() > 0
                        and img.first.get_attribute("src") != before_png, WIDGET_S, "the figure to be re-drawn")
            titles_after = json.loads(page.evaluate(_ASK_KERNEL, _TITLES))
            assert f'similarity: "{NEW_PROMPT}"' in titles_after, titles_after
            assert titles_after != titles_before
            body = page.inner_text("body")
            assert "cannot draw" not in body and "Error displaying widget" not in body

            page.locator(".widget-output img").first.scroll_into_view_if_needed()
            shot = tmp_path / "playground.png"
            page.screenshot(path=str(shot))
            print(f"screenshot: {shot}; browser console errors: {console_errors}")

            # saved to disk (the save awaited, not a fixed pause): every cell run, no error output
            assert page.evaluate(_SAVE), "the notebook is still unsaved after docmanager:save"
        finally:
            browser.close()
    assert shot.stat().st_size > 10_000
    nb = nbformat.read(work / NOTEBOOK.name, as_version=4)
    code_cells = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.execution_count is not None for c in code_cells)
    assert not [o for c in code_cells for o in c.outputs if o.output_type == "error"]
    assert not page_errors, f"uncaught errors in the page: {page_errors}"
    widget_errors = [m for m in console_errors if "widget" in m.lower()]
    assert not widget_errors, f"widget errors in the browser console: {widget_errors}"
