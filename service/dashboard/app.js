// The primo dashboard: one page over the job service's /v1 API, no framework, no build step.
// Views (the part of the URL after #): /jobs, /jobs/ID, /sets, /submit. Every element is built
// with textContent (never innerHTML), so nothing a job or a manifest holds is taken as markup.
"use strict";

const TERMINAL = ["succeeded", "failed", "cancelled"];
// A job page lists every event but progress from the API, a page of EVENT_PAGE at a time.
const HISTORY_TYPES = ["queued", "started", "retrying", "cancelling", "requeued", ...TERMINAL];
const EVENT_PAGE = 1000;
const STATUSES = ["queued", "running", "cancelling", ...TERMINAL];
const PAGE_SIZE = 20;
// Chromium opens at most 6 HTTP/1.1 connections per server: the jobs list follows this many
// event streams at once and leaves the rest for the API's answers (other jobs are re-read).
const LIVE_STREAMS = 4;
const LIST_REFRESH_MS = 10000;
const CURVE_REFRESH_MS = 5000;
const KEY_STORE = "primo-api-key";
const SVG = "http://www.w3.org/2000/svg";

// generation: how many times the page has left a view; a view whose answers come after it was
// left (a quick click elsewhere) draws nothing and follows nothing.
const state = {key: sessionStorage.getItem(KEY_STORE) || "", sets: null, leaving: [], generation: 0};
const $ = (selector) => document.querySelector(selector);

// --- DOM ------------------------------------------------------------------------------------

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  setAttrs(node, attrs);
  node.append(...children.flat(Infinity).filter((c) => c !== null && c !== undefined && c !== false).map(
    (c) => (c instanceof Node ? c : document.createTextNode(String(c)))));
  return node;
}

function svg(tag, attrs = {}, text) {
  const node = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (text !== undefined) node.textContent = text;
  return node;
}

function setAttrs(node, attrs) {
  for (const [k, v] of Object.entries(attrs)) {
    if (v === null || v === undefined || v === false) continue;
    if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
    else if (k === "text") node.textContent = v;
    else node.setAttribute(k, v === true ? "" : v);
  }
}

function notice(message) {
  const box = $("#notice");
  box.textContent = message || "";
  box.hidden = !message;
}

// --- formatting -----------------------------------------------------------------------------

function count(n) {
  // 768, 200k, 1.5M: what the CLI's --budget takes too.
  if (n === null || n === undefined) return "—";
  const a = Math.abs(n);
  for (const [unit, size] of [["G", 1e9], ["M", 1e6], ["k", 1e3]]) {
    if (a >= size) return `${+(n / size).toPrecision(3)}${unit}`;
  }
  return String(n);
}

function number(x, digits = 3) {
  return x === null || x === undefined || !Number.isFinite(x) ? "—" : x.toFixed(digits);
}

function duration(s) {
  if (s === null || s === undefined || !Number.isFinite(s)) return "—";
  s = Math.round(s);
  if (s < 60) return `${s} s`;
  if (s < 3600) return `${Math.floor(s / 60)} min ${String(s % 60).padStart(2, "0")} s`;
  return `${Math.floor(s / 3600)} h ${String(Math.floor((s % 3600) / 60)).padStart(2, "0")} min`;
}

function when(iso) {
  return iso ? new Date(iso).toLocaleString() : "—";
}

function badge(status) {
  return el("span", {class: `status ${status}`, "data-status": status}, status);
}

// --- the API --------------------------------------------------------------------------------

class ApiError extends Error {
  constructor(status, body) {
    const e = (body && body.error) || {};
    super(e.message || `HTTP ${status}`);
    Object.assign(this, {status, code: e.code || "http_error", field: e.field || null});
  }
}

// One request to the service with the key; the JSON answer (raw: the Response). A 401 asks for
// the key and clears the page.
async function api(path, {method = "GET", body, headers = {}, raw = false, signal} = {}) {
  const h = {...headers};
  if (state.key) h.Authorization = `Bearer ${state.key}`;
  if (body !== undefined && !(body instanceof Blob)) {
    h["Content-Type"] = "application/json";
    body = toJson(body);
  }
  let r;
  try {
    r = await fetch(path, {method, body, headers: h, signal, cache: "no-store"});
  } catch (e) {
    if (e.name === "AbortError") throw e;
    throw new ApiError(0, {error: {code: "unreachable", message: `cannot reach the primo service: ${e.message}`}});
  }
  if (r.status === 401) {
    askKey(state.key ? "The server refused this key (HTTP 401)." : "");
    throw new ApiError(401, await r.json().catch(() => null));
  }
  if (!r.ok) throw new ApiError(r.status, await r.json().catch(() => null));
  if (raw) return r;
  return r.status === 204 ? null : fromJson(await r.text());
}

// Integers beyond 2**53 (a seed may be up to 2**63 - 1) are not JavaScript numbers: they travel
// as their digits both ways, so the page neither sends nor shows a rounded one.
class Digits {
  constructor(text) {
    this.text = text;
  }
}

function toJson(value) {
  return JSON.stringify(value, (k, v) => (v instanceof Digits ? `\u0000${v.text}\u0000` : v))
    .replace(/"\\u0000(-?[0-9]+)\\u0000"/g, "$1");
}

function fromJson(text) {
  // The reviver's source text (Chromium 114+, Firefox 135+): unsafe integers kept as digits.
  return JSON.parse(text, (k, v, context) =>
    typeof v === "number" && context && /^-?[0-9]+$/.test(context.source) && !Number.isSafeInteger(v)
      ? context.source : v);
}

const enc = encodeURIComponent;

async function sets(fresh = false) {
  if (fresh || !state.sets) {
    const items = (await api("/v1/primitive-sets")).items;
    state.sets = new Map(items.map((s) => [s.id, s]));
  }
  return state.sets;
}

// Follow a job's event stream from after seq `after`: onEvent(event) for each, in order, until
// its terminal event (then onEnd()). Read with fetch, since EventSource cannot send the key; a
// dropped connection is resumed with Last-Event-ID. The server ends a stream without a terminal
// event only for a job that ended (or went) before its newest event `after`: with `endOnClose`
// that calls onEnd() instead of reconnecting. Returns a function that stops it.
function follow(jobId, onEvent, onEnd = () => {}, after = 0, endOnClose = false) {
  const control = new AbortController();
  let last = after;
  (async () => {
    for (;;) {
      try {
        const headers = {Accept: "text/event-stream"};
        if (last) headers["Last-Event-ID"] = String(last);
        const r = await api(`/v1/jobs/${enc(jobId)}/events/stream`, {raw: true, headers, signal: control.signal});
        const reader = r.body.pipeThrough(new TextDecoderStream()).getReader();
        let buffer = "";
        for (;;) {
          const {value, done} = await reader.read();
          if (done && endOnClose) {
            onEnd();
            return;
          }
          if (done) break;
          buffer += value.replace(/\r\n?/g, "\n");
          let end;
          while ((end = buffer.indexOf("\n\n")) >= 0) {
            const block = buffer.slice(0, end);
            buffer = buffer.slice(end + 2);
            const fields = {};
            for (const line of block.split("\n")) {
              if (!line || line.startsWith(":")) continue;
              const colon = line.indexOf(":");
              const name = colon < 0 ? line : line.slice(0, colon);
              fields[name] = (fields[name] ? fields[name] + "\n" : "") + line.slice(colon + 1).replace(/^ /, "");
            }
            if (fields.data === undefined || fields.event === "error") continue;  // error: reconnect below
            const event = JSON.parse(fields.data);
            last = event.seq;
            onEvent(event);
            if (TERMINAL.includes(event.type)) {
              control.abort();
              onEnd();
              return;
            }
          }
        }
      } catch (e) {
        if (control.signal.aborted) return;
        if (e.status === 401 || e.status === 404) {
          onEnd(e);
          return;
        }
      }
      await new Promise((done) => setTimeout(done, 1000));
      if (control.signal.aborted) return;
    }
  })();
  return () => control.abort();
}

// A job's file, fetched with the key and handed to the browser as a download.
async function download(jobId, name) {
  try {
    const r = await api(`/v1/jobs/${enc(jobId)}/artifacts/${enc(name)}`, {raw: true});
    const url = URL.createObjectURL(await r.blob());
    const a = el("a", {href: url, download: name, hidden: true});
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 60000);
  } catch (e) {
    if (e.status !== 401) notice(`Download of ${name} failed: ${e.message}`);
  }
}

// --- the key --------------------------------------------------------------------------------

function askKey(message) {
  state.key = "";
  sessionStorage.removeItem(KEY_STORE);
  leave();
  $("#main").replaceChildren();
  $("#forget-key").hidden = true;
  $("#key-prompt").hidden = false;
  $("#key-error").textContent = message;
  $("#api-key").focus();
}

async function useKey(event) {
  event.preventDefault();
  const key = $("#api-key").value;
  state.key = key;
  try {
    await api("/v1/tasks");
  } catch (e) {
    if (e.status !== 401) $("#key-error").textContent = e.message;
    return;
  }
  sessionStorage.setItem(KEY_STORE, key);
  $("#api-key").value = "";
  $("#key-prompt").hidden = true;
  $("#forget-key").hidden = false;
  route();
}

// --- routing --------------------------------------------------------------------------------

function onLeave(fn) {
  state.leaving.push(fn);
}

function leave() {
  state.generation++;
  for (const fn of state.leaving.splice(0)) fn();
}

// A function telling whether the view being drawn now is still the page's.
function current() {
  const generation = state.generation;
  return () => generation === state.generation;
}

async function route() {
  leave();
  notice("");
  const [path, query] = (location.hash.slice(1) || "/jobs").split("?");
  const params = new URLSearchParams(query || "");
  const parts = path.split("/").filter(Boolean);
  for (const a of document.querySelectorAll("nav a")) a.classList.toggle("here", a.dataset.nav === parts[0]);
  const main = $("#main");
  const shown = current();
  main.replaceChildren(el("p", {class: "loading"}, "Loading…"));
  try {
    if (parts[0] === "jobs" && parts[1]) await jobView(main, decodeURIComponent(parts[1]));
    else if (parts[0] === "sets") await setsView(main);
    else if (parts[0] === "submit") await submitView(main);
    else await jobsView(main, params);
  } catch (e) {
    if (e.status === 401 || !shown()) return;
    main.replaceChildren(el("p", {class: "error"}, e.message));
  }
}

// --- jobs -----------------------------------------------------------------------------------

const JOB_COLUMNS = ["job", "status", "task", "character", "model", "progress", "reward", "ETA", "submitted"];

function jobCells(job, known) {
  const set = known.get(job.primitive_set);
  return [
    el("a", {href: `#/jobs/${enc(job.id)}`}, job.id),
    badge(job.status),
    job.task,
    set ? set.character : "—",
    set ? set.model : "—",
    el("span", {class: "progress"}, el("progress", {max: job.budget, value: job.samples}),
       ` ${count(job.samples)} / ${count(job.budget)}`),
    number(job.reward),
    TERMINAL.includes(job.status) ? "—" : duration(job.eta_s),
    when(job.created_at),
  ];
}

function fillRow(row, job, known) {
  row.replaceChildren(...jobCells(job, known).map((c, i) => el("td", {"data-col": JOB_COLUMNS[i]}, c)));
  row.dataset.status = job.status;
}

// A progress event's figures onto a job as GET /v1/jobs/ID has them.
function withProgress(job, data) {
  return {...job, status: job.status === "queued" ? "running" : job.status,
          ...Object.fromEntries(["samples", "reward", "episode_length", "samples_per_s", "eta_s"]
            .filter((k) => k in data).map((k) => [k, data[k]]))};
}

async function jobsView(main, params) {
  const status = params.get("status") || "";
  const cursor = params.get("cursor") || "";
  const trail = (params.get("trail") || "").split(",").filter(Boolean);  // the cursors of the pages before
  const limit = params.get("limit") || "";  // jobs per page (the API's 1 to 200); PAGE_SIZE when absent
  // Newest first: the job just submitted, or still running, heads the list.
  const query = new URLSearchParams({limit: limit || PAGE_SIZE, order: "newest"});
  if (status) query.set("status", status);
  if (cursor) query.set("cursor", cursor);
  const shown = current();
  const [page, known] = await Promise.all([api(`/v1/jobs?${query}`), sets()]);
  if (!shown()) return;

  const link = (c, t) => {
    const q = new URLSearchParams();
    if (status) q.set("status", status);
    if (limit) q.set("limit", limit);
    if (c) q.set("cursor", c);
    if (t.length) q.set("trail", t.join(","));
    return `#/jobs?${q}`;
  };
  const filter = el("select", {id: "status-filter", onchange: (e) => {
    const q = new URLSearchParams();
    if (e.target.value) q.set("status", e.target.value);
    if (limit) q.set("limit", limit);
    location.hash = `#/jobs?${q}`;
  }}, el("option", {value: ""}, "every status"), STATUSES.map((s) => el("option", {value: s, selected: s === status}, s)));
  const body = el("tbody");
  const rows = new Map();
  for (const job of page.items) {
    const row = el("tr", {"data-job": job.id});
    fillRow(row, job, known);
    rows.set(job.id, {row, job});
    body.append(row);
  }
  const back = trail.length ? link(trail.at(-1) === "-" ? "" : trail.at(-1), trail.slice(0, -1)) : null;
  const next = page.next_cursor ? link(page.next_cursor, [...trail, cursor || "-"]) : null;
  main.replaceChildren(
    el("h2", {}, "Jobs"),
    el("p", {class: "toolbar"}, el("label", {}, "Status ", filter), " ",
       el("a", {href: "#/submit", class: "button"}, "Submit a job")),
    page.items.length
      ? el("table", {id: "jobs", class: "grid"}, el("thead", {}, el("tr", {}, JOB_COLUMNS.map((c) => el("th", {}, c)))), body)
      : el("p", {id: "no-jobs"}, status ? `No ${status} jobs.` : "No jobs yet."),
    el("p", {class: "pager"}, back ? el("a", {href: back, id: "previous-page"}, "← previous page") : null, " ",
       next ? el("a", {href: next, id: "next-page"}, "next page →") : null));

  // Live: the event streams of the page's unfinished jobs (LIVE_STREAMS of them), the rest re-read.
  const streams = new Map();
  const refresh = async (id) => {
    const entry = rows.get(id);
    try {
      entry.job = await api(`/v1/jobs/${enc(id)}`);
      fillRow(entry.row, entry.job, known);
    } catch (e) { /* deleted meanwhile: the next page read drops it */ }
  };
  const stream = () => {
    for (const [id, entry] of rows) {
      if (streams.size >= LIVE_STREAMS) break;
      if (TERMINAL.includes(entry.job.status) || streams.has(id)) continue;
      // From the job's newest event on: the list shows where a job stands, not its history.
      streams.set(id, follow(id, (event) => {
        if (event.type === "progress") {
          entry.job = withProgress(entry.job, event.data);
          fillRow(entry.row, entry.job, known);
        } else {
          refresh(id);
        }
      }, () => {
        streams.delete(id);
        refresh(id).then(stream);
      }, entry.job.last_event, true));
    }
  };
  stream();
  const timer = setInterval(async () => {
    for (const [id, entry] of rows) if (!streams.has(id) && !TERMINAL.includes(entry.job.status)) await refresh(id);
    stream();
  }, LIST_REFRESH_MS);
  onLeave(() => {
    clearInterval(timer);
    for (const stop of streams.values()) stop();
  });
}

function definitions(pairs) {
  return el("dl", {}, pairs.map(([k, v]) => [el("dt", {}, k), el("dd", {"data-key": k}, v)]));
}

function json(value) {
  return el("pre", {class: "json"}, JSON.stringify(value, null, 2));
}

async function jobView(main, id) {
  const shown = current();
  const [first, known] = await Promise.all([api(`/v1/jobs/${enc(id)}`), sets()]);
  if (!shown()) return;
  let job = first;
  const set = known.get(job.primitive_set);
  const head = el("div", {class: "job-head"});
  const summary = el("div");
  const artifacts = el("div", {id: "artifacts"});
  const curves = el("div", {id: "curves", class: "curves"});
  const attempts = el("tbody");
  const log = el("tbody");

  const renderJob = () => {
    const finished = TERMINAL.includes(job.status);
    head.replaceChildren(
      el("h2", {}, "Job ", el("code", {}, job.id), " ", badge(job.status)),
      el("p", {class: "actions"},
         finished ? null : el("button", {type: "button", id: "cancel", onclick: cancel}, "Cancel"),
         finished ? el("button", {type: "button", id: "delete", class: "danger", onclick: remove}, "Delete") : null));
    summary.replaceChildren(definitions([
      ["status", job.status], ["attempt", job.attempt],
      ["progress", el("span", {class: "progress"}, el("progress", {max: job.budget, value: job.samples}),
                      ` ${job.samples} / ${job.budget} env steps`)],
      ["reward / step", number(job.reward)], ["episode length", number(job.episode_length, 1)],
      ["env steps / s", number(job.samples_per_s, 0)], ["ETA", finished ? "—" : duration(job.eta_s)],
      ["submitted", when(job.created_at)], ["started", when(job.started_at)], ["finished", when(job.finished_at)],
      ...(job.error ? [["error", el("span", {class: "error"}, `${job.error.code}: ${job.error.message}`)]] : []),
    ]));
    artifacts.replaceChildren(job.artifacts.length
      ? el("ul", {}, job.artifacts.map((name) => el("li", {}, el("button", {
          type: "button", class: "link", "data-artifact": name, onclick: () => download(job.id, name)}, name))))
      : el("p", {}, "None yet."));
  };

  async function cancel() {
    if (!confirm(`Cancel job ${job.id}? A running job stops at its next iteration.`)) return;
    try {
      job = await api(`/v1/jobs/${enc(job.id)}/cancel`, {method: "POST"});
      renderJob();
    } catch (e) {
      if (e.status !== 401) notice(`Cancel failed: ${e.message}`);
    }
  }

  async function remove() {
    if (!confirm(`Delete job ${job.id} with its events and files? This cannot be undone.`)) return;
    try {
      await api(`/v1/jobs/${enc(job.id)}`, {method: "DELETE"});
      location.hash = "#/jobs";
    } catch (e) {
      if (e.status !== 401) notice(`Delete failed: ${e.message}`);
    }
  }

  // The curve: metrics.csv's rows (every iteration, with the reward terms; written every few
  // seconds while the job runs), then the progress events that came after its last row.
  let rows = [];
  let live = [];
  let loaded = 0;
  const drawCurves = () => {
    const lastRow = rows.length ? rows.at(-1).samples : -1;
    const points = [...rows, ...live.filter((p) => p.samples > lastRow)];
    const terms = [...new Set(rows.flatMap((r) => Object.keys(r).filter((k) => k.startsWith("r_"))))];
    const at = (key) => points.map((p) => [p.samples, p[key] ?? null]);
    curves.replaceChildren(
      lineChart({id: "reward-chart", title: "Reward per step", yLabel: "mean reward / step",
                 series: [{name: "reward", points: at("reward")},
                          ...terms.map((t) => ({name: t.slice(2), points: at(t), faint: true}))]}),
      lineChart({id: "length-chart", title: "Episode length", yLabel: "mean episode length (control steps)",
                 series: [{name: "episode_length", points: at("episode_length")}]}));
  };
  const loadCurve = async () => {
    loaded = Date.now();
    try {
      rows = (await api(`/v1/jobs/${enc(job.id)}/learning-curve`)).rows;
      drawCurves();
    } catch (e) { /* the next event tries again */ }
  };
  const reread = async () => {
    try {
      job = await api(`/v1/jobs/${enc(job.id)}`);
      renderJob();
    } catch (e) { /* deleted: the stream ends too */ }
  };

  renderJob();
  main.replaceChildren(
    head, summary,
    el("section", {}, el("h3", {}, "Learning curve"), curves),
    el("section", {}, el("h3", {}, "Artifacts"), artifacts),
    el("section", {}, el("h3", {}, "Request"), definitions([
      ["task", job.task],
      ["primitive set", el("a", {href: "#/sets"}, job.primitive_set)],
      ["character", set ? set.character : "—"], ["model", set ? set.model : "—"],
      ["mode", job.mode], ["budget", `${job.budget} env steps`], ["seed", job.seed], ["preset", job.preset],
      ["start", job.start], ["overrides", json(job.overrides)], ["metadata", json(job.metadata)]])),
    el("section", {}, el("h3", {}, "Attempts"), el("table", {id: "attempts", class: "grid"},
      el("thead", {}, el("tr", {}, ["attempt", "started", "from env step"].map((c) => el("th", {}, c)))), attempts)),
    el("section", {}, el("h3", {}, "Events"), el("table", {id: "events", class: "grid"},
      el("thead", {}, el("tr", {}, ["#", "time", "type", "data"].map((c) => el("th", {}, c)))), log)));
  await loadCurve();
  if (!shown()) return;

  const addEvent = (event) => {
    log.append(el("tr", {"data-type": event.type}, el("td", {}, event.seq), el("td", {}, when(event.created_at)),
                  el("td", {}, event.type), el("td", {}, el("code", {}, JSON.stringify(event.data)))));
    if (event.type === "started") {
      attempts.append(el("tr", {}, el("td", {}, event.data.attempt), el("td", {}, when(event.created_at)),
                         el("td", {}, event.data.samples)));
    }
  };
  // The history without its progress events (a long job has thousands; the curve holds their
  // figures), then the stream from the newest event on: nothing is replayed.
  let after = job.last_event || 0;
  let ended = false;
  try {
    for (let cursor = 0; ;) {
      const query = new URLSearchParams({after: cursor, limit: EVENT_PAGE});
      for (const type of HISTORY_TYPES) query.append("type", type);
      const page = await api(`/v1/jobs/${enc(job.id)}/events?${query}`);
      if (!shown()) return;
      for (const event of page.items) {
        addEvent(event);
        after = Math.max(after, event.seq);
        ended = ended || TERMINAL.includes(event.type);
      }
      if (page.items.length < EVENT_PAGE) break;
      cursor = Number(page.next_cursor);
    }
  } catch (e) {
    return;  // 401: the key prompt is up; 404: the job went
  }
  if (ended) {
    await reread();
    return;
  }

  const stop = follow(job.id, (event) => {
    addEvent(event);
    if (event.type === "progress") {
      job = withProgress(job, event.data);
      renderJob();
      live.push(event.data);
      if (Date.now() - loaded > CURVE_REFRESH_MS) loadCurve();
      else drawCurves();
    } else {
      reread();
    }
  }, async () => {
    await reread();
    await loadCurve();
  }, after);
  onLeave(stop);
}

// --- the learning curve ---------------------------------------------------------------------

function niceStep(span, n) {
  const raw = span / n;
  const p = 10 ** Math.floor(Math.log10(raw));
  const f = raw / p;
  return (f < 1.5 ? 1 : f < 3 ? 2 : f < 7 ? 5 : 10) * p;
}

function ticks(lo, hi, n) {
  const step = niceStep(hi - lo, n);
  const start = Math.floor(lo / step) * step;
  const end = Math.ceil(hi / step) * step;
  const out = [];
  for (let v = start; v <= end + step / 2; v += step) out.push(+v.toPrecision(12));
  return out;
}

// An SVG line chart of series [{name, points: [[x, y|null], ...], faint}] against env steps;
// a null y breaks the line. Each series is one <path class="series" data-series=NAME>.
function lineChart({id, title, yLabel, series, width = 560, height = 260}) {
  const m = {left: 58, right: 14, top: 40, bottom: 42};
  const chart = svg("svg", {id, class: "chart", viewBox: `0 0 ${width} ${height}`, role: "img", "aria-label": title});
  chart.append(svg("text", {x: m.left, y: 16, class: "title"}, title));
  const all = series.flatMap((s) => s.points).filter(([x, y]) => Number.isFinite(x) && Number.isFinite(y));
  if (!all.length) {
    chart.append(svg("text", {x: width / 2, y: height / 2, class: "empty", "text-anchor": "middle"},
                     "no iterations yet"));
    return chart;
  }
  let [x0, x1] = [Math.min(0, ...all.map((p) => p[0])), Math.max(...all.map((p) => p[0]))];
  let [y0, y1] = [Math.min(...all.map((p) => p[1])), Math.max(...all.map((p) => p[1]))];
  if (x1 === x0) x1 = x0 + 1;
  if (y1 === y0) [y0, y1] = [y0 - (Math.abs(y0) || 1) / 2, y1 + (Math.abs(y1) || 1) / 2];
  const xt = ticks(x0, x1, 5);
  const yt = ticks(y0, y1, 4);
  [x0, x1, y0, y1] = [xt[0], xt.at(-1), yt[0], yt.at(-1)];
  const X = (x) => m.left + ((x - x0) / (x1 - x0)) * (width - m.left - m.right);
  const Y = (y) => height - m.bottom - ((y - y0) / (y1 - y0)) * (height - m.top - m.bottom);
  const axes = svg("g", {class: "axes"});
  for (const t of xt) {
    axes.append(svg("line", {x1: X(t), x2: X(t), y1: Y(y0), y2: Y(y1), class: "grid"}));
    axes.append(svg("text", {x: X(t), y: Y(y0) + 16, "text-anchor": "middle"}, count(t)));
  }
  for (const t of yt) {
    axes.append(svg("line", {x1: X(x0), x2: X(x1), y1: Y(t), y2: Y(t), class: "grid"}));
    axes.append(svg("text", {x: X(x0) - 6, y: Y(t) + 4, "text-anchor": "end"}, +t.toPrecision(4)));
  }
  axes.append(svg("text", {x: (X(x0) + X(x1)) / 2, y: height - 6, "text-anchor": "middle", class: "label"},
                  "environment steps"));
  axes.append(svg("text", {x: 12, y: (Y(y0) + Y(y1)) / 2, "text-anchor": "middle", class: "label",
                           transform: `rotate(-90 12 ${(Y(y0) + Y(y1)) / 2})`}, yLabel));
  chart.append(axes);
  let legendX = m.left;
  series.forEach((s, i) => {
    let d = "";
    let pen = "M";
    for (const [x, y] of s.points) {
      if (!Number.isFinite(x) || !Number.isFinite(y)) {
        pen = "M";
        continue;
      }
      d += `${pen}${X(x).toFixed(1)},${Y(y).toFixed(1)}`;
      pen = "L";
    }
    const cls = `series s${i % 8}${s.faint ? " faint" : ""}`;
    chart.append(svg("path", {d, class: cls, "data-series": s.name}));
    const finite = s.points.filter(([x, y]) => Number.isFinite(x) && Number.isFinite(y));
    if (finite.length) {
      const [x, y] = finite.at(-1);  // the newest point, marked (a single point draws no line)
      chart.append(svg("circle", {cx: X(x), cy: Y(y), r: 2.5, class: `dot s${i % 8}`}));
    }
    if (series.length > 1) {
      chart.append(svg("line", {x1: legendX, x2: legendX + 14, y1: 28, y2: 28, class: cls}));
      const label = svg("text", {x: legendX + 18, y: 32, class: "legend"}, s.name);
      chart.append(label);
      legendX += 26 + 6.5 * s.name.length;
    }
  });
  return chart;
}

// --- primitive sets -------------------------------------------------------------------------

const UPLOAD_TYPES = [[/\.zip$/i, "application/zip"], [/\.(tar\.gz|tgz|gz)$/i, "application/gzip"],
                      [/\.tar$/i, "application/x-tar"]];

async function setsView(main) {
  const shown = current();
  const known = await sets(true);
  const details = await Promise.all([...known.keys()].map((id) => api(`/v1/primitive-sets/${enc(id)}`)));
  if (!shown()) return;
  const body = el("tbody");
  for (const s of details) {
    const m = s.manifest;
    const clips = Array.isArray(m.clips) ? m.clips : [];
    const final = m.final_metrics || {};
    body.append(el("tr", {"data-set": s.id},
      el("td", {}, el("code", {}, s.id)), el("td", {}, s.bundled ? "bundled" : "uploaded"),
      el("td", {}, s.character), el("td", {}, s.model), el("td", {}, s.k ?? "—"),
      el("td", {}, clips.length ? el("details", {}, el("summary", {}, `${clips.length} clips`),
                                     el("ul", {}, clips.map((c) => el("li", {}, c.file || JSON.stringify(c)))))
                              : m.task || "—"),
      el("td", {}, m.budget !== undefined ? count(m.budget) : "—"),
      el("td", {"data-col": "final"}, final.reward !== undefined
        ? `reward ${number(final.reward)}, episode ${number(final.episode_length, 1)} after ${count(final.samples)}`
        : "—"),
      el("td", {"data-col": "licence"}, s.licence || "none stated"),
      el("td", {}, el("details", {}, el("summary", {}, "manifest"), json(m))),
      el("td", {}, s.bundled ? null : el("button", {type: "button", class: "danger", "data-delete-set": s.id,
                                                    onclick: () => removeSet(s.id)}, "Delete"))));
  }
  const file = el("input", {type: "file", id: "set-file", accept: ".zip,.tar,.tar.gz,.tgz"});
  const upload = el("form", {id: "upload-set", onsubmit: async (e) => {
    e.preventDefault();
    const f = file.files[0];
    if (!f) return notice("Choose a .zip or .tar(.gz) of manifest.json and primitives.safetensors first.");
    const type = (UPLOAD_TYPES.find(([re]) => re.test(f.name)) || [null, "application/octet-stream"])[1];
    try {
      const s = await api("/v1/primitive-sets", {method: "POST", body: f, headers: {"Content-Type": type}});
      await setsView(main);
      notice(`Uploaded ${s.id}.`);
    } catch (err) {
      if (err.status !== 401) notice(`Upload refused: ${err.field ? err.field + ": " : ""}${err.message}`);
    }
  }}, el("label", {}, "Set archive ", file), el("button", {type: "submit"}, "Upload"));

  async function removeSet(id) {
    if (!confirm(`Delete the primitive set ${id} and its files? Finished jobs keep their artifacts.`)) return;
    try {
      await api(`/v1/primitive-sets/${enc(id)}`, {method: "DELETE"});
      await setsView(main);
    } catch (e) {
      if (e.status !== 401) notice(`Delete failed: ${e.message}`);
    }
  }

  main.replaceChildren(
    el("h2", {}, "Primitive sets"),
    el("table", {id: "sets", class: "grid"}, el("thead", {}, el("tr", {},
      ["id", "", "character", "model", "k", "corpus", "budget", "final metrics", "licence", "", ""]
        .map((c) => el("th", {}, c)))), body),
    el("h3", {}, "Upload a set"),
    el("p", {}, "One zip or tar(.gz) of manifest.json and primitives.safetensors, as ",
       el("code", {}, "primo pretrain"), " exports them (64 MiB at most)."),
    upload);
}

// --- submitting a job -----------------------------------------------------------------------

// "200k", "1M", "1e6": what the CLI takes. Anything else goes to the API as written, which says
// what is wrong with it beside the field.
function parseCount(text) {
  const t = text.trim();
  const m = /^(-?[0-9]+(?:\.[0-9]+)?(?:e[0-9]+)?)\s*([kKmMgG]?)$/.exec(t);
  if (!m) return t === "" ? undefined : t;
  if (/^-?[0-9]+$/.test(t) && !Number.isSafeInteger(Number(t))) return new Digits(t);
  const value = parseFloat(m[1]) * {"": 1, k: 1e3, m: 1e6, g: 1e9}[m[2].toLowerCase()];
  // 1.1M is 1100000 (not 1100000.0000000002); 1.5 stays 1.5, which the API refuses as a fraction.
  const whole = Math.round(value);
  return Math.abs(value - whole) < 1e-9 * Math.max(1, Math.abs(value)) ? whole : value;
}

function parseValue(text) {
  if (text === "true" || text === "false") return text === "true";
  const n = Number(text);
  return text !== "" && Number.isFinite(n) ? n : text;
}

function field(name, label, input, hint) {
  return el("div", {class: "field", "data-field": name},
            el("label", {for: input.id}, label), input,
            hint ? el("small", {}, hint) : null,
            el("span", {class: "field-error", id: `error-${name}`, role: "alert"}));
}

async function submitView(main) {
  const shown = current();
  const [tasks, known] = await Promise.all([api("/v1/tasks"), sets()]);
  if (!shown()) return;
  const option = (value, text, selected) => el("option", {value, selected}, text);
  const inputs = {
    task: el("select", {id: "task", name: "task"},
             tasks.items.map((t) => option(t.name, `${t.name} (${t.characters.join(", ")})`, t.name === "heading"))),
    primitive_set: el("select", {id: "primitive_set", name: "primitive_set"},
                      [...known.values()].map((s) => option(s.id, `${s.id} — ${s.character}, ${s.model}`,
                                                            s.id === "humanoid"))),
    mode: el("select", {id: "mode", name: "mode"}, option("gating", "gating"),
             option("gating+primitives", "gating+primitives")),
    budget: el("input", {id: "budget", name: "budget", value: "200k", inputmode: "numeric", autocomplete: "off"}),
    seed: el("input", {id: "seed", name: "seed", value: "0", inputmode: "numeric", autocomplete: "off"}),
    preset: el("input", {id: "preset", name: "preset", placeholder: "fast_transfer", autocomplete: "off"}),
    start: el("select", {id: "start", name: "start"}, option("default", "default"), option("reference", "reference")),
    overrides: el("textarea", {id: "overrides", name: "overrides", rows: 4, placeholder: "num_envs = 8\npolicy_lr = 1e-4"}),
  };
  const general = el("p", {class: "field-error", id: "error-form", role: "alert"});
  const form = el("form", {id: "submit-job", novalidate: true, onsubmit: async (e) => {
    e.preventDefault();
    for (const span of form.querySelectorAll(".field-error")) span.textContent = "";
    for (const div of form.querySelectorAll(".field")) div.classList.remove("invalid");
    const show = (name, message) => {
      const span = form.querySelector(`#error-${CSS.escape(name)}`) || general;
      span.textContent = message;
      span.closest(".field")?.classList.add("invalid");
    };
    const overrides = {};
    const lines = inputs.overrides.value.split("\n");
    for (let i = 0; i < lines.length; i++) {
      const line = lines[i].trim();
      if (!line || line.startsWith("#")) continue;
      const eq = line.indexOf("=");
      if (eq < 1) return show("overrides", `line ${i + 1}: write NAME = VALUE`);
      overrides[line.slice(0, eq).trim()] = parseValue(line.slice(eq + 1).trim());
    }
    const body = {task: inputs.task.value, primitive_set: inputs.primitive_set.value, mode: inputs.mode.value,
                  budget: parseCount(inputs.budget.value), seed: parseCount(inputs.seed.value),
                  start: inputs.start.value, overrides};
    if (inputs.preset.value.trim()) body.preset = inputs.preset.value.trim();
    if (body.seed === undefined) delete body.seed;
    try {
      const job = await api("/v1/jobs", {method: "POST", body});
      location.hash = `#/jobs/${enc(job.id)}`;
    } catch (err) {
      if (err.status === 401) return;
      // The API names the field at fault: "budget", "overrides.gamma" (shown by overrides).
      const name = err.field ? err.field.split(".")[0] : null;
      show(name && name in inputs ? name : "form", err.message);
    }
  }},
  field("task", "Task", inputs.task),
  field("primitive_set", "Primitive set", inputs.primitive_set),
  field("mode", "Mode", inputs.mode, "gating: train the gating network; +primitives: fine-tune them too"),
  field("budget", "Budget", inputs.budget, "environment steps: 768, 200k, 1M"),
  field("seed", "Seed", inputs.seed),
  field("preset", "Preset", inputs.preset, "a preset name; empty: fast_transfer"),
  field("start", "Start", inputs.start, "reference: episodes start in the set's corpus (heading, carry, dribble)"),
  field("overrides", "Overrides", inputs.overrides, "one PPO setting per line, NAME = VALUE"),
  el("p", {}, el("button", {type: "submit", id: "submit"}, "Submit")), general);
  main.replaceChildren(el("h2", {}, "Submit a job"), form);
}

// --- start ----------------------------------------------------------------------------------

async function start() {
  $("#key-form").addEventListener("submit", useKey);
  $("#forget-key").addEventListener("click", () => askKey(""));
  $("#forget-key").hidden = !state.key;
  window.addEventListener("hashchange", route);
  fetch("/healthz").then((r) => r.json()).then((h) => {
    $("#server").textContent = `primo ${h.version} · ${h.workers} worker${h.workers === 1 ? "" : "s"}`;
  }).catch(() => {});
  try {
    await api("/v1/tasks");  // a 401 asks for the key instead
  } catch (e) {
    if (e.status === 401) return;
  }
  route();
}

start();
