"""A real headless Chromium runs a job through the page: upload, prompt, Stylize; the 3D views show the mesh."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from PIL import Image

from tests.apps.helpers import write_meshes
from tests.pipeline.viewer_browser import Browser


def _set(browser: Browser, selector: str, value: str) -> None:
    """Type ``value`` into a field as a user would: the framework hears the input and change events."""
    browser.evaluate(f"""(() => {{ const e = document.querySelector({json.dumps(selector)}); e.focus();
        const proto = e.tagName === 'TEXTAREA' ? HTMLTextAreaElement.prototype : HTMLInputElement.prototype;
        Object.getOwnPropertyDescriptor(proto, 'value').set.call(e, {json.dumps(value)});
        e.dispatchEvent(new Event('input', {{bubbles: true}})); e.dispatchEvent(new Event('change', {{bubbles: true}}));
        }})()""")


def _enter_and_leave(browser: Browser, selector: str) -> None:
    for kind in ("keyDown", "keyUp"):  # a dropdown with its own values takes what was typed on Enter
        browser._call("Input.dispatchKeyEvent", {"type": kind, "key": "Enter", "code": "Enter",
                                                 "windowsVirtualKeyCode": 13}, session=True)
    browser.evaluate(f"document.querySelector({json.dumps(selector)}).blur()")


def _upload(browser: Browser, selector: str, path) -> None:
    document = browser._call("DOM.getDocument", {"depth": -1, "pierce": True}, session=True)
    node = browser._call("DOM.querySelector", {"nodeId": document["root"]["nodeId"], "selector": selector},
                         session=True)["nodeId"]
    browser._call("DOM.setFileInputFiles", {"nodeId": node, "files": [str(path)]}, session=True)


def _mesh_fraction(image: np.ndarray | None) -> float:
    """The share of a 3D view's pixels that differ from its background (its corner) in colour: the mesh drawn."""
    if image is None:
        return 0.0
    background = image[2, 2]
    return float((np.abs(image - background).max(axis=-1) > 0.08).mean())


def _text(browser: Browser, selector: str) -> str:
    return browser.evaluate(f"document.querySelector({json.dumps(selector)})?.innerText || ''")


@pytest.mark.slow
def test_a_job_through_the_page_shows_its_progress_and_the_mesh_in_the_3d_views(app_server, tmp_path):
    meshes = write_meshes(tmp_path / "meshes")
    with Browser(size=(1280, 1400)) as browser:
        browser.open(app_server.url)
        browser.wait_for(lambda: browser.evaluate("!!document.querySelector('#prompt textarea')"), 60, "the form")
        _upload(browser, "#mesh-upload input[type=file]", meshes["bands"])
        _set(browser, "#prompt textarea", "a red sphere")
        _set(browser, "#iterations input", "20")
        _set(browser, "#encoder input", "demo")
        _enter_and_leave(browser, "#encoder input")
        info = browser.wait_for(lambda: "group:left" in browser.evaluate(
            "[...document.querySelectorAll('textarea')].map(t => t.value).join(' ')") or None, 90, "what info says")
        assert info
        browser.evaluate("document.querySelector('#stylize').click()")
        # while it trains: the progress line and the live preview in its 3D view, on one screenshot
        browser.wait_for(lambda: "iteration" in _text(browser, "#status") and _mesh_fraction(
            browser.screenshot("#live canvas")) > 0.02 or None, 240, "the progress and the live mesh")
        status = _text(browser, "#status")
        box = browser.evaluate("(() => { const a = document.querySelector('#status').getBoundingClientRect(), "
                               "b = document.querySelector('#live').getBoundingClientRect(); "
                               "return [a.x, a.y, b.right - a.x, b.bottom - a.y]; })()")
        page = browser.screenshot("body")
        shot = page[int(box[1]):int(box[1] + box[3]), int(box[0]):int(box[0] + box[2])]
        Image.fromarray((shot * 255).astype(np.uint8)).save(tmp_path / "training.png")
        if os.environ.get("TEXT2MESH_APP_SCREENSHOTS"):  # to look at it by eye
            Image.fromarray((shot * 255).astype(np.uint8)).save(os.environ["TEXT2MESH_APP_SCREENSHOTS"])
        assert "iteration" in status and " of 20" in status, status
        text_band = shot[:40]  # the progress line above the view: dark text on the page's light background
        assert (text_band.max(axis=-1) < 0.4).mean() > 0.005
        live = browser.screenshot("#live canvas")
        assert _mesh_fraction(live) > 0.02
        # the end: the result's 3D view shows the stylized GLB and the downloads are offered
        browser.wait_for(lambda: _text(browser, "#status").startswith("done") or None, 300, "the end of the run")
        browser.wait_for(lambda: _mesh_fraction(browser.screenshot("#result canvas")) > 0.02 or None, 60,
                         "the result in its 3D view")
        assert "final score" in _text(browser, "#status")
        result = browser.screenshot("#result canvas")
        drawn = np.abs(result - result[2, 2]).max(axis=-1) > 0.08
        assert (result[drawn][:, 0] - result[drawn][:, 2]).mean() > 0.03  # "a red sphere": redder than blue
