// Drives the supervisor page in Debian's Chromium for native/tests/browser.rs: link, live
// cloud, the active module, attention colouring, and labelling a recording, then a reload.
// Prints progress lines and, last, `RESULT <json>`. Env: SANER_URL, SANER_ARTIFACTS, CHROMIUM.
import { launchChromium } from "./launch.mjs";
import { mkdirSync } from "node:fs";

const url = process.env.SANER_URL;
const artifacts = process.env.SANER_ARTIFACTS ?? ".";
mkdirSync(artifacts, { recursive: true });
const log = (...a) => console.log("page:", ...a);

const browser = await launchChromium();
const result = {};
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  page.on("console", (m) => log("console", m.type(), m.text()));
  page.on("pageerror", (e) => log("page error", String(e)));
  await page.goto(url);
  await page.waitForSelector('#link-status[data-state="linked"]', { timeout: 30_000 });
  log("linked");
  await page.waitForFunction(() => Number(document.querySelector("#point-count").textContent) > 0, null, { timeout: 240_000 });
  await page.waitForFunction(() => document.querySelector("#active-module").textContent !== "none yet", null, { timeout: 60_000 });
  result.pointCount = Number(await page.textContent("#point-count"));
  result.activeModule = await page.textContent("#active-module");
  result.viewProblem = await page.textContent("#view-problem");
  log("points", result.pointCount, "active module", result.activeModule);
  // Paused, the cloud stays the same, so the two screenshots differ only by the colouring.
  await page.click("#pause");
  await page.waitForFunction(() => document.querySelector("#agent").textContent.includes(", paused"), null, { timeout: 15_000 });
  await page.waitForTimeout(1000);
  const view = await page.$("#view");
  const rgb = await view.screenshot({ path: `${artifacts}/view-rgb.png` });
  const rgbAgain = await view.screenshot();
  result.viewSteady = Buffer.compare(rgb, rgbAgain) === 0;
  await page.selectOption("#colour-mode", "action-attention");
  await page.waitForFunction(() => document.querySelector("#legend").textContent.includes("action stream"));
  await page.waitForTimeout(300);
  const attention = await view.screenshot({ path: `${artifacts}/view-attention.png` });
  result.legend = await page.textContent("#legend");
  result.viewChanged = Buffer.compare(rgb, attention) !== 0;
  await page.click("#resume");

  // Labelling: open the first recording, go to its second frame, toggle it as a keyframe,
  // name the task.
  await page.click("#list-recordings");
  await page.waitForSelector("[data-recording]", { timeout: 30_000 });
  result.recording = await page.getAttribute("[data-recording]", "data-recording");
  await page.click("[data-recording]");
  await page.waitForFunction(() => document.querySelector("#frame-info").textContent.startsWith("frame 1 of"), null, { timeout: 30_000 });
  await page.waitForFunction(() => Number(document.querySelector("#recording-points").textContent) > 0, null, { timeout: 30_000 });
  await page.$eval("#frame-slider", (s) => { s.value = "1"; s.dispatchEvent(new Event("input")); });
  await page.waitForFunction(() => document.querySelector("#frame-info").textContent.startsWith("frame 2 of"));
  result.frameInfo = await page.textContent("#frame-info");
  result.markedBefore = (await page.textContent("#mark-keyframe")) === "Unmark keyframe";
  await page.click("#mark-keyframe");
  await page.waitForFunction((was) => (document.querySelector("#mark-keyframe").textContent === "Unmark keyframe") !== was,
    result.markedBefore, { timeout: 30_000 });
  result.markedAfter = (await page.textContent("#mark-keyframe")) === "Unmark keyframe";
  await page.fill("#task-name", "wipe-counter");
  await page.click("#save-task");
  await page.waitForFunction(() => document.querySelector("#recording-task").textContent === "wipe-counter", null, { timeout: 30_000 });
  await page.screenshot({ path: `${artifacts}/page.png` });
  log("labelled", result.recording);

  // Stop reaches the agent (its status says so), and Resume undoes it.
  await page.click("#stop");
  await page.waitForFunction(() => document.querySelector("#agent").textContent.includes(", stopped"), null, { timeout: 15_000 });
  result.stopped = true;
  await page.click("#resume");
  await page.waitForFunction(() => !document.querySelector("#agent").textContent.includes(", stopped"), null, { timeout: 15_000 });
  result.resumed = true;

  // After a reload the page shows what the agent stored.
  await page.reload();
  await page.waitForSelector('#link-status[data-state="linked"]', { timeout: 30_000 });
  await page.waitForFunction(() => Number(document.querySelector("#point-count").textContent) > 0, null, { timeout: 120_000 });
  await page.click("#list-recordings");
  await page.waitForSelector(`[data-recording="${result.recording}"]`, { timeout: 30_000 });
  await page.click(`[data-recording="${result.recording}"]`);
  await page.waitForFunction(() => document.querySelector("#recording-task").textContent === "wipe-counter", null, { timeout: 30_000 });
  result.taskAfterReload = await page.textContent("#recording-task");
  await page.screenshot({ path: `${artifacts}/page-after-reload.png` });
} catch (e) {
  result.error = String(e);
} finally {
  await browser.close();
}
console.log("RESULT " + JSON.stringify(result));
