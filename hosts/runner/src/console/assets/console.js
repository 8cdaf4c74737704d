// The Mulligan console's page: draws the view the runner pushes over the WebSocket and sends the
// operator's clicks and keys as actions. No build step; served from the `mulligan` binary.
"use strict";

const $ = (id) => document.getElementById(id);
let client = null;
let operator = false;
let view = null;
let shownSeq = -1;
let socket = null;
let retry = 500;

function fmtTime(s) {
  if (s == null) return "–";
  s = Math.round(s);
  const h = Math.floor(s / 3600), m = Math.floor((s % 3600) / 60), r = s % 60;
  return h > 0 ? `${h} h ${m} min` : m > 0 ? `${m} min ${r} s` : `${r} s`;
}

function showMessage(text) {
  const m = $("message");
  m.hidden = !text;
  m.textContent = text || "";
}

async function act(action, extra) {
  if (!view) return;
  const at = performance.timeOrigin + performance.now();
  const body = Object.assign({ client, action, at_ms: at }, extra || {});
  if (view.episode && action !== "pause" && action !== "resume") body.episode = view.episode.id;
  // Window-level performance.now() is shared with the timings the tests read.
  window.mulliganClicks = (window.mulliganClicks || []);
  window.mulliganClicks.push({ action, stage: body.stage, episode: body.episode, at });
  try {
    const r = await fetch("/api/action", {
      method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
    });
    const answer = await r.json();
    showMessage(r.ok ? "" : answer.error);
  } catch (e) {
    showMessage("the runner cannot be reached: " + e);
  }
}

function el(tag, attrs, text) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  if (text != null) e.textContent = text;
  return e;
}

function labelButtons(container, ep) {
  const box = container.querySelector(".label-buttons");
  box.replaceChildren();
  const ok = el("button", { class: "big success", "data-action": "success" }, "Success");
  ok.append(el("kbd", {}, "S"));
  ok.onclick = () => act("success");
  box.append(ok);
  view.stages.forEach((name, k) => {
    const b = el("button", { class: "big fail", "data-action": "failure", "data-stage": String(k) }, `Failed at ${k + 1}: ${name}`);
    b.append(el("kbd", {}, String(k + 1)));
    b.onclick = () => act("failure", { stage: k });
    box.append(b);
  });
  const locked = !operator || ep.pending || ep.committed;
  box.querySelectorAll("button").forEach((b) => { b.disabled = !!locked; });
}

function outcomeText(label) {
  if (!label) return "";
  return label.success ? "Success" : `Failed at ${label.stage + 1}: ${view.stages[label.stage] || label.stage}`;
}

function render() {
  const v = view;
  $("campaign").textContent = v.campaign;
  $("task").textContent = v.task;
  $("round").textContent = v.rounds ? `${v.round} of ${v.rounds}` : String(v.round);
  $("phase").textContent = v.phase || "–";
  $("count").textContent = v.total ? `${v.done} done · ${Math.max(0, v.total - v.done)} left` : "–";
  $("eta").textContent = fmtTime(v.eta_s);
  $("optime").textContent = fmtTime(v.operator_s);
  const role = $("role");
  if (!v.live) { role.textContent = "Read-only: campaign not running here"; role.className = "badge viewer"; }
  else if (operator) { role.textContent = "Operator"; role.className = "badge operator"; }
  else { role.textContent = "Read-only: another console is in control"; role.className = "badge viewer"; }
  const pause = $("pause");
  pause.textContent = v.paused ? "Resume" : "Pause";
  pause.classList.toggle("on", v.paused);
  pause.disabled = !operator || !v.live;
  showMessage(v.message);

  const screens = ["idle", "setup", "running", "outcome", "finished"];
  let screen = v.screen === "read-only" ? "idle" : v.screen;
  for (const s of screens) $("screen-" + s).hidden = s !== screen;
  document.body.dataset.screen = v.screen;
  const ep = v.episode;
  document.body.dataset.episode = ep ? String(ep.id) : "";

  if (screen === "idle") {
    const titles = { train: "Training", evaluate: "Evaluation", collect: "Collection", demonstrations: "Demonstrations" };
    $("idle-title").textContent = !v.live ? "Campaign (read-only)" : v.paused ? "Paused" : (titles[v.phase] || "Waiting");
    $("idle-text").textContent = !v.live
      ? "No campaign runs in this process: this page shows its store."
      : v.paused ? "The campaign holds before the next episode. Press Resume (P) to go on."
      : v.phase === "train" ? "The models of this round are being trained; the next episode follows." : "The next episode is being prepared.";
  }
  if (screen === "setup" && ep) {
    if (shownSeq !== v.screen_seq) {
      $("card").innerHTML = ep.card_svg;
      $("setup-name").textContent = ep.name;
      $("setup-task").textContent = ep.task;
      const tbody = $("poses").querySelector("tbody");
      tbody.replaceChildren();
      for (const p of ep.poses) {
        const tr = el("tr", p.moved ? { class: "moved" } : {});
        tr.append(el("td", {}, p.name), el("td", { class: "num" }, p.x_cm.toFixed(1)),
          el("td", { class: "num" }, p.y_cm.toFixed(1)), el("td", { class: "num" }, p.yaw_deg.toFixed(1)));
        tbody.append(tr);
      }
      const changes = $("changes");
      changes.replaceChildren();
      if (ep.changes.length === 0) changes.append(el("li", {}, "first episode of this run: set every object up"));
      for (const c of ep.changes) changes.append(el("li", c.endsWith(": unchanged") ? {} : { class: "moved" }, c));
      const stages = $("stages");
      stages.replaceChildren(...v.stages.map((s) => el("li", {}, s)));
    }
    const ready = $("ready");
    ready.hidden = !ep.ready_needed;
    ready.disabled = !operator || ep.ready;
    $("setup-note").textContent = !ep.ready_needed ? "The simulator sets this episode up itself."
      : ep.ready ? "Ready sent: the robot is starting…"
      : ep.requested ? "Place every object as the card shows, then press Ready."
      : "Place every object as the card shows; the robot is getting ready.";
  }
  if (screen === "running" && ep) {
    const c = $("controller");
    c.textContent = ep.controller === "operator" ? "OPERATOR" : "POLICY";
    c.classList.toggle("operator", ep.controller === "operator");
    $("elapsed").textContent = ep.elapsed_s.toFixed(1);
    $("steps").textContent = String(ep.step);
    $("run-name").textContent = ep.name;
    $("run-task").textContent = ep.task;
    $("cf").hidden = !ep.can_counterfactual;
    $("cf").disabled = !operator || ep.counterfactual;
    $("cf").textContent = ep.counterfactual ? "Counterfactual demo asked for" : "Counterfactual demo";
    if (!ep.counterfactual) $("cf").append(el("kbd", {}, "C"));
    $("abort").disabled = !operator || ep.aborting;
    $("run-labels").hidden = !ep.labels;
    if (ep.labels && shownSeq !== v.screen_seq) labelButtons($("run-labels"), ep);
    drawCameras(v.cameras);
  }
  if (screen === "outcome" && ep) {
    $("out-name").textContent = ep.name;
    $("out-time").textContent = `${ep.elapsed_s.toFixed(1)} s, ${ep.step} steps`;
    if (shownSeq !== v.screen_seq) labelButtons($("out-labels"), ep);
    $("cf2").hidden = !ep.can_counterfactual;
    $("cf2").disabled = !operator || ep.counterfactual;
  }
  const pending = ep && ep.pending;
  for (const box of [$("pending")]) {
    box.hidden = !pending && !(ep && ep.committed);
  }
  if (pending) {
    $("pending-text").textContent = outcomeText(pending);
    $("pending-left").textContent = pending.remaining_s.toFixed(1);
    $("undo").disabled = !operator;
    $("commit").disabled = !operator;
    $("undo").hidden = $("commit").hidden = false;
  } else if (ep && ep.committed) {
    $("pending-text").textContent = outcomeText(ep.committed) + " — sent";
    $("pending-left").textContent = "0";
    $("undo").hidden = $("commit").hidden = true;
  }
  if (pending && screen === "running") {
    // A label given while running shows on the outcome strip too.
    $("screen-outcome").hidden = false;
  }
  const recent = $("recent").querySelector("tbody");
  recent.replaceChildren(...v.recent.map((r) => {
    const tr = el("tr");
    const outcome = r.aborted ? "aborted (runs again)" : r.success ? "success" : `failed at ${r.failed_stage}`;
    tr.append(el("td", {}, r.name), el("td", {}, r.purpose),
      el("td", { class: r.aborted ? "" : r.success ? "good" : "bad" }, outcome));
    return tr;
  }));
  shownSeq = v.screen_seq;
  const now = performance.timeOrigin + performance.now();
  if (ep && ep.id !== (window.mulliganRendered || {}).episode) {
    // How long the card took from the runner to the screen (the console's part of "outcome →
    // next card"), for the benchmark.
    window.mulliganCardDelays = (window.mulliganCardDelays || []);
    window.mulliganCardDelays.push(now - ep.posted_at_ms);
  }
  window.mulliganRendered = { seq: v.screen_seq, screen: v.screen, episode: ep ? ep.id : null, at: now };
}

const cameraSeq = {};
function drawCameras(cameras) {
  const box = $("cameras");
  cameras.forEach(([name, seq], i) => {
    let fig = box.querySelector(`figure[data-i="${i}"]`);
    if (!fig) {
      fig = el("figure", { "data-i": String(i) });
      fig.append(el("img", { alt: name }), el("figcaption", {}, name));
      box.append(fig);
    }
    if (cameraSeq[i] !== seq) {
      cameraSeq[i] = seq;
      fig.querySelector("img").src = `/api/camera/${i}?n=${seq}`;
    }
  });
}

function connect() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  socket = new WebSocket(`${proto}//${location.host}/api/ws`);
  socket.onmessage = (m) => {
    const data = JSON.parse(m.data);
    client = data.client;
    window.mulliganClient = client;
    operator = data.operator;
    view = data.view;
    retry = 500;
    render();
  };
  socket.onclose = () => {
    $("role").textContent = "reconnecting…";
    $("role").className = "badge";
    setTimeout(connect, retry);
    retry = Math.min(retry * 2, 5000);
  };
}

document.addEventListener("keydown", (e) => {
  if (!view || !operator || e.ctrlKey || e.metaKey || e.altKey) return;
  const ep = view.episode;
  const screen = view.screen;
  const key = e.key;
  if (key === "p" || key === "P") { act(view.paused ? "resume" : "pause"); e.preventDefault(); return; }
  if (!ep) return;
  if (key === " " && screen === "setup" && ep.ready_needed) { act("ready"); e.preventDefault(); }
  else if ((key === "c" || key === "C") && ep.can_counterfactual) act("counterfactual");
  else if (key === "Escape" && (screen === "running" || screen === "setup")) act("abort");
  else if (ep.labels && (screen === "running" || screen === "outcome")) {
    if (key === "s" || key === "S") act("success");
    else if (/^[1-9]$/.test(key) && Number(key) <= view.stages.length) act("failure", { stage: Number(key) - 1 });
    else if ((key === "u" || key === "U" || key === "Backspace") && ep.pending) act("undo");
    else if (key === "Enter" && ep.pending) act("commit");
  }
});

$("ready").onclick = () => act("ready");
$("cf").onclick = () => act("counterfactual");
$("cf2").onclick = () => act("counterfactual");
$("abort").onclick = () => act("abort");
$("undo").onclick = () => act("undo");
$("commit").onclick = () => act("commit");
$("pause").onclick = () => act(view && view.paused ? "resume" : "pause");
connect();
