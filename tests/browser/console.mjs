// Drives a running campaign's operator console in Debian's headless Chromium, as an operator
// would: only clicks and key presses in the page. Run by hosts/runner/tests/console.rs:
//
//   node console.mjs URL OUT_DIR
//
// For every episode: Space on the Set-up screen (and, once, a double click on Ready), C on every
// supervised episode, and on the Outcome screen a label from a fixed cycle (success, failed at
// stage 1, failed at stage 2, ...), once undone and relabelled, then Enter. A second console
// (tablet size) opens midway and must be read-only. Every HTTP response and WebSocket frame the
// pages receive is written to OUT_DIR/traffic.jsonl (the blinding check reads it), screenshots
// of each screen at laptop and tablet sizes to OUT_DIR/*.png, and one JSON line with what was
// clicked and the timings to standard output.
import { chromium } from "playwright-core";
import fs from "node:fs";
import path from "node:path";

const [url, out] = process.argv.slice(2);
if (!url || !out) {
  console.error("usage: node console.mjs URL OUT_DIR");
  process.exit(2);
}
fs.mkdirSync(out, { recursive: true });
// MULLIGAN_BROWSER_DIE_AFTER=N: the console dies (the browser is killed) once the episode after N
// labelled ones is running, as a tablet that crashes mid-episode would.
const dieAfter = process.env.MULLIGAN_BROWSER_DIE_AFTER ? Number(process.env.MULLIGAN_BROWSER_DIE_AFTER) : null;
const deadline = Date.now() + Number(process.env.MULLIGAN_BROWSER_SECONDS || 240) * 1000;
const executablePath = process.env.MULLIGAN_CHROMIUM || "/usr/bin/chromium-headless-shell";
const browser = await chromium.launch({
  executablePath,
  args: ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync"],
});
const traffic = fs.createWriteStream(path.join(out, "traffic.jsonl"));
function record(page, who) {
  page.on("response", async (r) => {
    let body = "";
    try { body = (await r.body()).toString("utf8"); } catch { /* redirects, aborted */ }
    traffic.write(JSON.stringify({ who, kind: "http", url: r.url(), status: r.status(), body }) + "\n");
  });
  page.on("websocket", (ws) => {
    traffic.write(JSON.stringify({ who, kind: "ws-open", url: ws.url() }) + "\n");
    ws.on("framereceived", (f) => traffic.write(JSON.stringify({ who, kind: "ws", body: String(f.payload) }) + "\n"));
  });
}

const laptop = await browser.newContext({ viewport: { width: 1366, height: 768 } });
const page = await laptop.newPage();
record(page, "operator");
page.on("console", (m) => { if (m.type() === "error") console.error("page:", m.text()); });
await page.goto(url);

const state = () => page.evaluate(() => ({
  rendered: window.mulliganRendered || null,
  role: document.getElementById("role").textContent,
  purpose: document.body.dataset.screen,
}));
async function waitFor(pred, what) {
  while (Date.now() < deadline) {
    const s = await page.evaluate(() => window.mulliganRendered || null);
    if (s && pred(s)) return s;
    await page.waitForTimeout(15);
  }
  throw new Error("timed out waiting for " + what);
}
const shots = new Set();
async function shot(p, name, screen) {
  if (shots.has(name)) return;
  // The second console lags the first by a frame or two: only its matching screen counts.
  if (screen && (await p.evaluate(() => document.body.dataset.screen)) !== screen) return;
  shots.add(name);
  await p.screenshot({ path: path.join(out, name + ".png"), fullPage: true });
}
const episodeInfo = () => page.evaluate(async () => {
  const r = await fetch("/api/state");
  const v = await r.json();
  return v.episode ? { id: v.episode.id, name: v.episode.name, purpose: v.episode.purpose, stages: v.stages.length } : null;
});

const labels = [];
const outcomeToCard = [];
let cycle = 0;
let doubleClicked = false;
let undone = false;
let second = null;
let lastEpisode = null;
let pendingNext = null; // { at, episode } of an outcome sent, until the next card shows
let secondConsole = null;
const cfAsked = new Set();
let cameraSeen = null;
let reloaded = null;
let paused = null;

for (;;) {
  const s = await waitFor((r) => r.screen !== "idle" || false, "a screen other than idle")
    .catch((e) => { throw e; });
  if (s.screen === "finished") break;
  if (pendingNext && s.screen === "setup" && s.episode !== pendingNext.episode) {
    outcomeToCard.push(s.at - pendingNext.at);
    pendingNext = null;
  }
  const ep = await episodeInfo();
  if (!ep) { await page.waitForTimeout(20); continue; }
  if (s.screen === "setup") {
    if (lastEpisode === ep.id) { await page.waitForTimeout(20); continue; }
    lastEpisode = ep.id;
    if (!reloaded && ep.purpose === "evaluation") {
      // A page that reloads gets the current state: the same episode on the same screen.
      await page.reload();
      const r = await waitFor((x) => x.screen === "setup", "the set-up screen after a reload");
      reloaded = { before: ep.id, after: r.episode };
    }
    await shot(page, "setup-laptop");
    if (second) await shot(second, "setup-tablet", "setup");
    if (!doubleClicked) {
      doubleClicked = true;
      await page.dblclick("#ready");
    } else {
      await page.keyboard.press("Space");
    }
    await waitFor((r) => r.screen !== "setup" || r.episode !== ep.id, "the episode to start");
    continue;
  }
  if (s.screen === "running") {
    if (dieAfter !== null && labels.length >= dieAfter) {
      console.log(JSON.stringify({ died_in: ep, labels }));
      process.exit(0);
    }
    if (ep.purpose === "collection" && !cfAsked.has(ep.id)) {
      // C on every supervised episode (the Mulligan arm acts on it, HG-DAgger records it).
      cfAsked.add(ep.id);
      await page.keyboard.press("c");
    }
    if (!cameraSeen) {
      cameraSeen = await page.evaluate(() => {
        const img = document.querySelector("#cameras img");
        return img && img.complete && img.naturalWidth > 0 ? { width: img.naturalWidth, name: img.alt } : null;
      });
    }
    await shot(page, cameraSeen ? "running-laptop" : "running-laptop-first");
    if (second) await shot(second, "running-tablet", "running");
    if (ep.purpose === "collection" && !paused) {
      // Pause (P): the campaign holds before the next episode until Resume.
      await page.keyboard.press("p");
      paused = { episode: ep.id };
    }
    if (!second && ep.purpose === "evaluation") {
      const tablet = await browser.newContext({ viewport: { width: 820, height: 1180 }, hasTouch: true });
      second = await tablet.newPage();
      record(second, "second");
      await second.goto(url);
      await second.waitForFunction(() => window.mulliganRendered);
      await second.waitForTimeout(300);
      const role = await second.evaluate(() => document.getElementById("role").textContent);
      const abortDisabled = await second.evaluate(() => document.getElementById("abort").disabled);
      // Its own client id, forging an action the page would not offer it: refused.
      const forged = await second.evaluate(async () => {
        const r = await fetch("/api/action", { method: "POST", headers: { "Content-Type": "application/json" },
          body: JSON.stringify({ client: window.mulliganClient, action: "pause" }) });
        return { status: r.status, body: await r.text() };
      });
      secondConsole = { role, abort_disabled: abortDisabled, forged };
    }
    await page.waitForTimeout(40);
    continue;
  }
  if (s.screen === "outcome") {
    if (ep.purpose === "collection" && !cfAsked.has(ep.id)) {
      // The episode ended before the running screen was seen: C on the outcome screen.
      cfAsked.add(ep.id);
      await page.keyboard.press("c");
      await page.waitForFunction(() => document.getElementById("cf2").disabled);
    }
    await shot(page, "outcome-laptop");
    if (second) await shot(second, "outcome-tablet", "outcome");
    // A label from the cycle: success, then failed at stage 1..n.
    const k = cycle++ % (ep.stages + 1);
    const key = k === 0 ? "s" : String(k);
    if (!undone) {
      undone = true;
      await page.keyboard.press(k === 0 ? "1" : "s");
      await page.waitForSelector("#pending:not([hidden])");
      await shot(page, "pending-laptop");
      await page.keyboard.press("u");
      await page.waitForSelector("#pending", { state: "hidden" });
    }
    await page.keyboard.press(key);
    await page.waitForSelector("#pending:not([hidden])");
    const at = await page.evaluate(() => performance.timeOrigin + performance.now());
    await page.keyboard.press("Enter");
    labels.push({ episode: ep.id, name: ep.name, purpose: ep.purpose, success: k === 0, stage: k === 0 ? null : k - 1 });
    pendingNext = { at, episode: ep.id };
    await waitFor((r) => r.episode !== ep.id || r.screen === "finished" || r.screen === "idle", "the episode to end");
    if (paused && paused.episode === ep.id && !paused.held_ms) {
      const t = Date.now();
      await page.waitForTimeout(1000);
      const held = await page.evaluate(() => ({ screen: document.body.dataset.screen, title: document.getElementById("idle-title").textContent }));
      await shot(page, "paused-laptop");
      await page.keyboard.press("p");
      paused.held_ms = Date.now() - t;
      paused.screen = held.screen;
      paused.title = held.title;
      pendingNext = null;
    }
    continue;
  }
  await page.waitForTimeout(20);
}

await page.screenshot({ path: path.join(out, "finished-laptop.png"), fullPage: true });
const timings = await page.evaluate(async () => {
  try { return await (await fetch("/api/timings")).json(); } catch { return null; }
});
const clicks = await page.evaluate(() => window.mulliganClicks || []);
const cardDelays = await page.evaluate(() => window.mulliganCardDelays || []);
await browser.close();
traffic.end();
console.log(JSON.stringify({ labels, outcome_to_card_ms: outcomeToCard, timings, second_console: secondConsole, camera: cameraSeen, reloaded, paused, clicks: clicks.length, card_delays_ms: cardDelays }));
