"""The dashboard (service/dashboard/) in a real browser: Debian's Chromium driven by Playwright for
Python against a real `primo serve` on loopback, training a real (tiny) job; and its assets served
without the key while /v1 keeps needing it (in process)."""
from __future__ import annotations

import re
import warnings
from pathlib import Path

import httpx
import pytest
from service_helpers import TINY, Server, set_archive

from service.app import create_app
from service.config import Settings

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # starlette's note on httpx versions
    from fastapi.testclient import TestClient

CHROMIUM = Path("/usr/bin/chromium")
# --headless etc., and no background networking: without these Chromium keeps trying to reach
# Google's services, which a closed network answers slowly or not at all.
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
TRAINING_S = 240  # a 768-step job takes ~10 s alone; the suite may run beside other work
POINT = re.compile(r"[ML](-?[0-9.]+),(-?[0-9.]+)")


def test_the_page_is_public_and_its_data_is_not(tmp_path):
    settings = Settings(data_dir=tmp_path / "data", workers=0, api_key="k3y")
    with TestClient(create_app(settings)) as client:
        page = client.get("/")
        assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
        assert '<script src="/dashboard/app.js"' in page.text
        for name, media in (("app.js", "text/javascript"), ("style.css", "text/css")):
            r = client.get(f"/dashboard/{name}")
            assert r.status_code == 200 and r.headers["content-type"].startswith(media), name
        # Assets by name from a fixed table: the package's Python files and other paths are not.
        for path in ("/dashboard/__init__.py", "/dashboard/..%2F__init__.py", "/dashboard/"):
            assert client.get(path).status_code == 404, path
        assert client.get("/v1/jobs").status_code == 401
        assert client.get("/v1/jobs", headers={"Authorization": "Bearer k3y"}).status_code == 200
        assert "/" not in client.get("/openapi.json").json()["paths"]  # the page is not part of the API


@pytest.fixture(scope="module")
def browser():
    if not CHROMIUM.exists():
        pytest.skip(f"Chromium not found at {CHROMIUM} (apt-get install chromium; .ci/run does)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright (the dev extra) is not installed")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield browser
        browser.close()


@pytest.fixture
def page(browser):
    context = browser.new_context(accept_downloads=True, viewport={"width": 1280, "height": 1000})
    page = context.new_page()
    page.js_errors = []
    page.on("pageerror", lambda e: page.js_errors.append(str(e)))
    yield page
    context.close()
    assert not page.js_errors, page.js_errors


def path_points(page, selector: str) -> list[tuple[float, float]]:
    return [(float(x), float(y)) for x, y in POINT.findall(page.locator(selector).get_attribute("d") or "")]


def test_submit_a_job_watch_it_succeed_with_its_curve_and_download_its_artifact(page, tmp_path):
    from playwright.sync_api import expect
    data = tmp_path / "data"
    server = Server(data, env={"PRIMO_API_KEY": ""}).start()
    try:
        page.goto(server.url + "/#/submit")
        page.select_option("#task", "dribble")  # a task with reward terms
        page.select_option("#primitive_set", "humanoid")
        page.fill("#overrides", "\n".join(f"{k} = {v}" for k, v in TINY.items()))
        # The API's 422 shown beside the field it names, and nothing queued.
        page.fill("#budget", "0")
        page.click("#submit")
        expect(page.locator("#error-budget")).to_have_text("budget: Input should be greater than or equal to 1")
        expect(page.locator(".field.invalid")).to_have_attribute("data-field", "budget")
        page.fill("#budget", "768")
        page.fill("#overrides", "\n".join([*(f"{k} = {v}" for k, v in TINY.items()), "gamma = 2"]))
        page.click("#submit")
        expect(page.locator("#error-overrides")).to_contain_text("overrides.gamma: Input should be less than or equal to 1")
        expect(page.locator("#error-budget")).to_be_empty()
        assert httpx.get(f"{server.url}/v1/jobs").json()["items"] == []

        page.fill("#overrides", "\n".join(f"{k} = {v}" for k, v in TINY.items()))
        page.fill("#seed", str(2 ** 63 - 1))  # beyond JavaScript's exact integers: sent and shown as digits
        page.click("#submit")
        page.wait_for_url(re.compile(r"#/jobs/[^/]+$"))
        job_id = page.url.rsplit("/", 1)[1]
        expect(page.locator('dd[data-key="seed"]')).to_have_text(str(2 ** 63 - 1))
        expect(page.locator(".job-head .status")).to_have_text("succeeded", timeout=TRAINING_S * 1000)
        assert httpx.get(f"{server.url}/v1/jobs/{job_id}").json()["seed"] == 2 ** 63 - 1

        # The curve: one point per iteration (256, 512, 768 steps), drawn from the API's rows.
        curve = httpx.get(f"{server.url}/v1/jobs/{job_id}/learning-curve").json()["rows"]
        assert [r["samples"] for r in curve] == [256, 512, 768]
        reward = '#reward-chart path[data-series="reward"]'
        page.wait_for_function(f"() => (document.querySelector('{reward}').getAttribute('d').match(/[ML]/g) || [])"
                               ".length === 3")
        points = path_points(page, reward)
        xs, ys = [p[0] for p in points], [p[1] for p in points]
        assert xs == sorted(xs) and len(set(xs)) == 3 and all(0 < x < 560 and 0 < y < 260 for x, y in points)
        # Higher reward is drawn higher (smaller y): the plotted order is the API's.
        rewards = [r["reward"] for r in curve]
        assert all(ys[i] <= ys[j] for i in range(3) for j in range(3) if rewards[i] > rewards[j])
        assert ys[0] != ys[-1] or rewards[0] == rewards[-1]
        # An iteration in which no episode ended has no length (null): a gap, not a point.
        lengths = [r["episode_length"] for r in curve if r["episode_length"] is not None]
        assert lengths and len(path_points(page, '#length-chart path[data-series="episode_length"]')) == len(lengths)
        terms = sorted(k[2:] for k in curve[0] if k.startswith("r_"))
        assert len(terms) >= 2 and sorted(page.locator("#reward-chart path.faint").evaluate_all(
            "ps => ps.map(p => p.dataset.series)")) == terms

        types = page.locator("#events tbody tr").evaluate_all("rows => rows.map(r => r.dataset.type)")
        assert types[:2] == ["queued", "started"] and types[-1] == "succeeded" and "progress" in types
        expect(page.locator("#attempts tbody tr")).to_have_count(1)
        expect(page.locator('dd[data-key="progress"]')).to_contain_text("768 / 768")
        # Opened afresh, the page loads the history without its progress events (the curve and
        # the summary hold their figures) and follows nothing more for a finished job.
        page.reload()
        expect(page.locator('#events tr[data-type="succeeded"]')).to_have_count(1)
        assert page.locator("#events tbody tr").evaluate_all("rows => rows.map(r => r.dataset.type)") == [
            "queued", "started", "succeeded"]
        expect(page.locator("#attempts tbody tr")).to_have_count(1)
        expect(page.locator('dd[data-key="progress"]')).to_contain_text("768 / 768")
        page.wait_for_function(f"() => (document.querySelector('{reward}').getAttribute('d').match(/[ML]/g) || [])"
                               ".length === 3")

        with page.expect_download() as download:
            page.click('[data-artifact="gating.safetensors"]')
        assert download.value.suggested_filename == "gating.safetensors"
        assert Path(download.value.path()).read_bytes() == (data / "jobs" / job_id / "gating" /
                                                            "gating.safetensors").read_bytes()

        page.click('nav a[data-nav="jobs"]')
        row = page.locator(f'#jobs tr[data-job="{job_id}"]')
        expect(row).to_have_attribute("data-status", "succeeded")
        expect(row.locator('[data-col="progress"]')).to_contain_text("768 / 768")
        expect(row.locator('[data-col="character"]')).to_have_text("humanoid")
        page.select_option("#status-filter", "failed")
        expect(page.locator("#no-jobs")).to_have_text("No failed jobs.")

        page.click('nav a[data-nav="sets"]')
        expect(page.locator('#sets tr[data-set="humanoid"] [data-col="licence"]')).to_contain_text("MIT")
    finally:
        server.stop()


def test_with_a_key_the_page_asks_for_it_and_shows_nothing_without_it(page, tmp_path, humanoid_set):
    from playwright.sync_api import expect
    key = "dash-k3y"
    server = Server(tmp_path / "data", env={"PRIMO_API_KEY": key}).start()
    try:
        page.goto(server.url + "/")
        expect(page.locator("#key-prompt")).to_be_visible()
        expect(page.locator("#main")).to_be_empty()
        page.fill("#api-key", "wrong")
        page.click("#key-form button")
        expect(page.locator("#key-error")).to_have_text("The server refused this key (HTTP 401).")
        expect(page.locator("#main")).to_be_empty()
        page.fill("#api-key", key)
        page.click("#key-form button")
        expect(page.locator("#key-prompt")).to_be_hidden()
        expect(page.locator("#no-jobs")).to_have_text("No jobs yet.")

        # Everything with the key: a submission, the event stream (fetch, with the header), a
        # cancel and a delete, each asked for confirmation first.
        page.click('nav a[data-nav="submit"]')
        page.fill("#budget", "1M")
        page.fill("#overrides", "\n".join(f"{k} = {v}" for k, v in TINY.items()))
        page.click("#submit")
        page.wait_for_url(re.compile(r"#/jobs/[^/]+$"))
        job_id = page.url.rsplit("/", 1)[1]
        expect(page.locator('#events tr[data-type="queued"]')).to_have_count(1)
        expect(page.locator('dd[data-key="progress"]')).to_contain_text(" / 1000000 env steps")
        # The list's progress moves live, from the job's event stream.
        page.click('nav a[data-nav="jobs"]')
        progress = page.locator(f'#jobs tr[data-job="{job_id}"] [data-col="progress"]')
        expect(progress).to_contain_text("/ 1M")
        first = progress.text_content()
        expect(progress).not_to_have_text(first, timeout=TRAINING_S * 1000)
        expect(page.locator(f'#jobs tr[data-job="{job_id}"]')).to_have_attribute("data-status", "running")

        # Pages by the API's cursor, newest first: three jobs, two a page (the other two wait behind the first).
        headers = {"X-API-Key": key}
        queued = [httpx.post(f"{server.url}/v1/jobs", headers=headers, json={
            "task": "heading", "primitive_set": "humanoid", "budget": 1000, "seed": i}).json()["id"] for i in (1, 2)]
        shown = lambda: page.locator("#jobs tbody tr").evaluate_all("rows => rows.map(r => r.dataset.job)")
        page.goto(f"{server.url}/#/jobs?limit=2")
        expect(page.locator("#jobs tbody tr")).to_have_count(2)
        assert shown() == [queued[1], queued[0]]
        page.click("#next-page")
        expect(page.locator("#jobs tbody tr")).to_have_count(1)
        assert shown() == [job_id] and page.locator("#next-page").count() == 0
        page.click("#previous-page")
        expect(page.locator(f'#jobs tr[data-job="{queued[0]}"]')).to_have_count(1)
        page.select_option("#status-filter", "queued")
        expect(page.locator("#jobs tbody tr")).to_have_count(2)
        assert shown() == queued[::-1] and page.locator("#next-page").count() == 0
        for other in queued:
            assert httpx.post(f"{server.url}/v1/jobs/{other}/cancel", headers=headers).json()["status"] == "cancelled"
            assert httpx.delete(f"{server.url}/v1/jobs/{other}", headers=headers).status_code == 204
        page.goto(f"{server.url}/#/jobs/{job_id}")
        posts = []
        page.on("request", lambda r: posts.append(r.url) if r.method == "POST" else None)
        page.once("dialog", lambda d: d.dismiss())
        page.click("#cancel")
        assert posts == []  # dismissed: nothing sent
        page.once("dialog", lambda d: d.accept())
        page.click("#cancel")
        expect(page.locator(".job-head .status")).to_have_text("cancelled", timeout=TRAINING_S * 1000)
        expect(page.locator('#events tr[data-type="cancelled"]')).to_have_count(1)
        assert posts == [f"{server.url}/v1/jobs/{job_id}/cancel"]
        page.once("dialog", lambda d: d.accept())
        page.click("#delete")
        expect(page.locator("#no-jobs")).to_have_text("No jobs yet.")
        assert httpx.get(f"{server.url}/v1/jobs/{job_id}", headers=headers).status_code == 404

        archive = tmp_path / "humanoid.tar.gz"
        archive.write_bytes(set_archive(humanoid_set))
        page.click('nav a[data-nav="sets"]')
        page.set_input_files("#set-file", str(archive))
        page.click("#upload-set button")
        uploaded = page.locator("#sets tr", has=page.locator("[data-delete-set]"))
        expect(uploaded).to_have_count(1)
        set_id = uploaded.get_attribute("data-set")
        assert set_id.startswith("humanoid-")
        page.once("dialog", lambda d: d.accept())
        page.click(f'[data-delete-set="{set_id}"]')
        expect(page.locator(f'#sets tr[data-set="{set_id}"]')).to_have_count(0)
        assert httpx.get(f"{server.url}/v1/primitive-sets/{set_id}", headers=headers).status_code == 404

        page.click("#forget-key")
        expect(page.locator("#key-prompt")).to_be_visible()
        expect(page.locator("#main")).to_be_empty()
    finally:
        server.stop()
