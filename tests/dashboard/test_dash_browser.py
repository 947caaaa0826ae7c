"""The dashboard page in a real browser: headless Debian chromium driven by Playwright.

Starts a real `bftslam swarm` (processes over Zenoh) with its dashboard, checks the REST API
against it (blocks come from the nodes' ``chain`` queryables), loads the page, waits for the map
to draw all robots, scenes and loop-closure edges, for the chain to grow and for the Byzantine
robots to be marked, measures the update rate, and saves a screenshot in the test's output
folder (``tmp_path``; keep it with ``--basetemp DIR``).
"""

import itertools
import shutil
import signal
import subprocess
import sys
import time

import httpx
import pytest

from bftslam.swarm import free_port

pytestmark = pytest.mark.integration

CHROMIUM = shutil.which("chromium")


@pytest.fixture(scope="module")
def live_swarm(tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("live")
    port = free_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "bftslam",
            "swarm",
            "--duration",
            "900",
            "--speed",
            "10",
            "--byzantine",
            "2",
            "--no-proximity-filter",
            "--port",
            str(port),
            "--out",
            str(tmp_path / "run"),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 90
    url = f"http://127.0.0.1:{port}"
    while True:  # readiness: the dashboard answers once the swarm has started it
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:] if proc.stderr else ""
        try:
            if httpx.get(f"{url}/healthz", timeout=1.0).json()["nodes"] == 8:
                break
        except (httpx.HTTPError, KeyError, ValueError):
            pass
        assert time.monotonic() < deadline, "the swarm's dashboard did not come up"
        time.sleep(0.2)
    yield url
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(120)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def max_height(page) -> int:
    cells = page.locator("#heads tbody tr td:nth-child(2)").all_inner_texts()
    return max((int(c) for c in cells if c.strip().isdigit()), default=-1)


def _canvas(page, name: str) -> int:
    return int(page.eval_on_selector("canvas#map", f"c => Number(c.dataset.{name}) || 0"))


def test_rest_api_of_a_live_swarm(live_swarm):
    nodes = httpx.get(f"{live_swarm}/api/nodes").json()
    assert sorted(n["id"] for n in nodes) == list(range(8))
    assert httpx.get(f"{live_swarm}/api/nodes/99").status_code == 404
    assert httpx.get(f"{live_swarm}/api/nodes/0/blocks", params={"limit": 0}).status_code == 422
    assert httpx.get(f"{live_swarm}/api/map", params={"node": "x"}).status_code == 422
    consensus = httpx.get(f"{live_swarm}/api/consensus").json()
    assert consensus["nodes"] == 8
    assert httpx.get(f"{live_swarm}/api/proximity").status_code == 200
    reputation = httpx.get(f"{live_swarm}/api/reputation", params={"node": 0})
    assert reputation.status_code == 200
    deadline = time.monotonic() + 60
    while True:  # node 0's canonical chain, fetched from its chain queryable, reaches its head
        head = httpx.get(f"{live_swarm}/api/nodes/0").json()["head"]
        page = httpx.get(
            f"{live_swarm}/api/nodes/0/blocks",
            params={"from_height": max(0, head["height"] - 20), "limit": 50},
        ).json()
        hashes = [b["hash"] for b in page["blocks"]]
        if page["source"] == "chain" and head["hash"] in hashes:
            break
        assert time.monotonic() < deadline, (page["source"], head, hashes[-3:])
        time.sleep(0.5)
    assert all(b["parent_hash"] == a["hash"] for a, b in itertools.pairwise(page["blocks"]))
    by_height = httpx.get(f"{live_swarm}/api/nodes/0/blocks/{head['height']}").json()
    assert by_height["hash"] == head["hash"]
    small = httpx.get(f"{live_swarm}/api/map", params={"node": 0, "max_points": 20}).json()
    assert all(len(t["poses"]) <= 20 for t in small["estimate"] + small["ground_truth"])


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed")
def test_page_draws_the_live_swarm(live_swarm, tmp_path):
    playwright = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        page.goto(live_swarm + "/")
        page.wait_for_selector('canvas#map[data-robots="8"]', timeout=60_000)
        assert page.locator("#heads tbody tr").count() == 8
        page.wait_for_function(  # loop closures drawn between optimised keyframes, scenes
            "() => { const c = document.querySelector('canvas#map');"
            " return Number(c.dataset.loopClosures) > 0 && Number(c.dataset.scenes) > 0; }",
            timeout=90_000,
        )
        # Byzantine robots 6 and 7 are marked on the map and in the reputation bars
        page.wait_for_selector('canvas#map[data-byzantine="2"]', timeout=30_000)
        page.wait_for_selector('#bars[data-byzantine="2"]', timeout=30_000)
        assert page.locator("#heads td.byz").count() == 2
        assert page.locator("#blocks tbody tr").count() > 0
        draws, t0 = _canvas(page, "draws"), time.monotonic()
        page.wait_for_timeout(5_000)
        rate = (_canvas(page, "draws") - draws) / (time.monotonic() - t0)
        assert rate >= 1.0, f"the page redrew {rate:.2f} times a second"
        first = max_height(page)
        page.wait_for_function(
            "h => Math.max(...[...document.querySelectorAll('#heads tbody tr td:nth-child(2)')]"
            ".map(td => Number(td.textContent) || 0)) > h",
            arg=first,
            timeout=60_000,
        )
        assert max_height(page) > first
        lcs = {k: _canvas(page, k) for k in ("lcValidated", "lcPending", "lcRefused")}
        page.screenshot(path=str(tmp_path / "dashboard.png"), full_page=True)
        browser.close()
    assert (tmp_path / "dashboard.png").stat().st_size > 10_000
    print(f"screenshot {tmp_path / 'dashboard.png'}; redraws/s {rate:.2f}; loop closures {lcs}")


@pytest.fixture(scope="module")
def recording(dense_run, tmp_path_factory):
    """The shared in-process run (conftest.dense_run) as an MCAP recording."""
    from node.keys import Keys
    from runfiles.recording import RunWriter, decode_payload

    result, messages = dense_run
    path = tmp_path_factory.mktemp("recording") / "run.mcap"
    keys = Keys(result.genesis.swarm)
    with RunWriter(path) as writer:
        meta = {"type": "run", "v": 2, "robots": 8, "byzantine": [6, 7], "attack": "constant:9"}
        writer.write(keys.swarm_topic("run"), meta, 10**9)
        for i, (key, payload, _t) in enumerate(messages, start=1):
            writer.write(key, decode_payload(keys.parse(key)[1], payload), 10**9 + i)
    return path


@pytest.fixture
def dashboard_with_token(recording):
    """``bftslam dashboard --mcap`` with its token from ``$BFTSLAM_DASHBOARD_TOKEN``."""
    import os

    port = free_port()
    env = {**os.environ, "BFTSLAM_DASHBOARD_TOKEN": "s3cret"}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "bftslam",
            "dashboard",
            "--mcap",
            str(recording),
            "--port",
            str(port),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=env,
    )
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 90
    while True:
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:] if proc.stderr else ""
        try:
            if httpx.get(f"{url}/healthz", timeout=1.0).json()["nodes"] == 8:
                break
        except (httpx.HTTPError, KeyError, ValueError):
            pass
        assert time.monotonic() < deadline, "the dashboard did not come up"
        time.sleep(0.2)
    yield url
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed")
def test_page_asks_for_the_token_once_and_never_puts_it_in_a_url(dashboard_with_token, tmp_path):
    url = dashboard_with_token
    assert httpx.get(f"{url}/api/nodes", params={"token": "s3cret"}).status_code == 401
    playwright = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        requests = []
        page.on("request", lambda r: requests.append((r.url, r.headers.get("authorization"))))
        page.goto(url + "/")
        page.wait_for_selector("#token-form", state="visible", timeout=30_000)
        assert page.text_content("#conn") == "token needed"
        page.screenshot(path=str(tmp_path / "dashboard-token-prompt.png"))
        page.fill("#token", "wrong")
        page.click("#token-form button")
        page.wait_for_function(
            "() => document.querySelector('#conn').textContent === 'wrong token'", timeout=30_000
        )
        assert page.is_visible("#token-form")
        page.fill("#token", "s3cret")
        page.click("#token-form button")
        page.wait_for_selector('canvas#map[data-robots="8"]', timeout=60_000)
        assert page.is_hidden("#token-form")
        page.reload()  # the tab keeps the token: no second prompt
        page.wait_for_selector('canvas#map[data-robots="8"]', timeout=60_000)
        assert page.is_hidden("#token-form")
        page.screenshot(path=str(tmp_path / "dashboard-token.png"), full_page=True)
        # a new tab has no token; a link may carry it in its fragment, dropped once read
        link = browser.new_page()
        link.on("request", lambda r: requests.append((r.url, r.headers.get("authorization"))))
        link.goto(url + "/#token=s3cret")
        link.wait_for_selector('canvas#map[data-robots="8"]', timeout=60_000)
        assert link.url == url + "/" and link.is_hidden("#token-form")
        browser.close()
    api_calls = [(u, auth) for u, auth in requests if "/api/" in u]
    assert all("s3cret" not in u for u, _ in requests)
    assert api_calls and api_calls[-1][1] == "Bearer s3cret"
