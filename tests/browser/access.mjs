// Drives the supervisor page over TLS with a sign-in, for native/tests/browser.rs: no cookie
// gets the login page and no link; a viewer sees the cloud but its forged label request is
// refused; a labeller names a recording's task; an operator's stop reaches the agent.
// Prints progress lines and, last, `RESULT <json>`.
// Env: SANER_URL, SANER_PASSWORD, SANER_FORGED_LABEL (hex of a remote-api frame),
// SANER_ARTIFACTS, CHROMIUM.
import { launchChromium } from "./launch.mjs";
import { mkdirSync } from "node:fs";

const url = process.env.SANER_URL;
const password = process.env.SANER_PASSWORD;
const forged = process.env.SANER_FORGED_LABEL;
const artifacts = process.env.SANER_ARTIFACTS ?? ".";
mkdirSync(artifacts, { recursive: true });
const log = (...a) => console.log("access:", ...a);

const browser = await launchChromium();
const result = {};

// The agent's certificate is self-signed: the test accepts it, as a supervisor would after
// comparing the printed fingerprint.
async function freshPage() {
  const context = await browser.newContext({ ignoreHTTPSErrors: true, viewport: { width: 1280, height: 800 } });
  const page = await context.newPage();
  page.on("console", (m) => log("console", m.type(), m.text()));
  page.on("pageerror", (e) => log("page error", String(e)));
  return { context, page };
}

// Open a WebSocket to /link from inside the page (same origin, the page's cookies), send
// `hex` if given, and resolve with what happened: "refused", or the text of the first frame
// that mentions `expect`.
function linkFromPage(page, hex, expect) {
  return page.evaluate(([hex, expect]) => new Promise((resolve) => {
    const ws = new WebSocket(`wss://${location.host}/link`);
    ws.binaryType = "arraybuffer";
    let opened = false;
    const timer = setTimeout(() => resolve(opened ? "no answer" : "timeout"), 15000);
    ws.onopen = () => {
      opened = true;
      if (!hex) { clearTimeout(timer); ws.close(); resolve("open"); return; }
      ws.send(new Uint8Array(hex.match(/../g).map((b) => parseInt(b, 16))));
    };
    ws.onmessage = (e) => {
      const text = new TextDecoder("utf-8", { fatal: false }).decode(e.data);
      if (text.includes(expect)) { clearTimeout(timer); ws.close(); resolve(text.slice(text.indexOf("refused"))); }
    };
    ws.onclose = () => { if (!opened) { clearTimeout(timer); resolve("refused"); } };
  }), [hex, expect]);
}

async function signIn(page, name) {
  await page.goto(url);
  await page.waitForSelector("#login", { timeout: 30_000 });
  await page.fill("#name", name);
  await page.fill("#password", password);
  await Promise.all([page.waitForNavigation(), page.click("#sign-in")]);
  await page.waitForSelector('#link-status[data-state="linked"]', { timeout: 30_000 });
  log("signed in as", name);
}

try {
  // No cookie: the login page, and /link refused.
  {
    const { context, page } = await freshPage();
    await page.goto(url);
    await page.waitForSelector("#login", { timeout: 30_000 });
    result.loginUrl = new URL(page.url()).pathname;
    result.linkWithoutSession = await linkFromPage(page, null, "");
    await page.fill("#name", "viewer");
    await page.fill("#password", "not the password");
    await Promise.all([page.waitForNavigation(), page.click("#sign-in")]);
    result.wrongPassword = await page.textContent("#login-message");
    await page.screenshot({ path: `${artifacts}/login.png` });
    await context.close();
  }

  // A viewer: the cloud, greyed-out controls, and a forged label request refused.
  {
    const { context, page } = await freshPage();
    await signIn(page, "viewer");
    await page.waitForFunction(() => Number(document.querySelector("#point-count").textContent) > 0, null, { timeout: 240_000 });
    result.viewerPoints = Number(await page.textContent("#point-count"));
    result.viewerRole = await page.textContent("#role");
    result.viewerSaveDisabled = await page.isDisabled("#save-task");
    result.viewerStopDisabled = await page.isDisabled("#stop");
    result.viewerRefusal = await linkFromPage(page, forged, "may not publish");
    await page.screenshot({ path: `${artifacts}/viewer.png` });
    await Promise.all([page.waitForNavigation(), page.click("#logout")]);
    result.afterLogout = new URL(page.url()).pathname;
    await context.close();
  }

  // A labeller names the first recording's task.
  {
    const { context, page } = await freshPage();
    await signIn(page, "labeler");
    result.labelerStopDisabled = await page.isDisabled("#stop");
    await page.click("#list-recordings");
    await page.waitForSelector("[data-recording]", { timeout: 30_000 });
    result.recording = await page.getAttribute("[data-recording]", "data-recording");
    await page.click("[data-recording]");
    await page.waitForFunction(() => document.querySelector("#frame-info").textContent.startsWith("frame 1 of"), null, { timeout: 30_000 });
    await page.fill("#task-name", "named-by-labeler");
    await page.click("#save-task");
    await page.waitForFunction(() => document.querySelector("#recording-task").textContent === "named-by-labeler", null, { timeout: 30_000 });
    result.labelled = true;
    await page.screenshot({ path: `${artifacts}/labeler.png` });
    await context.close();
  }

  // An operator stops the robot.
  {
    const { context, page } = await freshPage();
    await signIn(page, "operator");
    await page.waitForFunction(() => document.querySelector("#agent").textContent.includes("("), null, { timeout: 30_000 });
    await page.click("#stop");
    await page.waitForFunction(() => document.querySelector("#agent").textContent.includes(", stopped"), null, { timeout: 15_000 });
    result.operatorStopped = true;
    await page.screenshot({ path: `${artifacts}/operator.png` });
    await context.close();
  }
} catch (e) {
  result.error = String(e);
} finally {
  await browser.close();
}
console.log("RESULT " + JSON.stringify(result));
