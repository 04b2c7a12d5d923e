// The page's own frame rate and latency against `saner serve --cloud-test N` (see
// scripts/bench-page): opens the page in headless Chromium, waits for the stream, then
// samples the page's draw rate and publish-to-receipt latency for 10 s.
// Prints `BENCH <json>`. Env: SANER_URL, CHROMIUM.
import { chromium } from "playwright-core";

const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM ?? "/usr/bin/chromium",
  headless: true,
  args: ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-quic",
    "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync"],
});
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  await page.goto(process.env.SANER_URL);
  await page.waitForFunction(() => Number(document.querySelector("#point-count").textContent) > 0, null, { timeout: 60_000 });
  await page.waitForTimeout(2000);
  const frames0 = Number(await page.textContent("#frames-received"));
  const t0 = Date.now();
  const rates = [];
  const latencies = [];
  while (Date.now() - t0 < 10_000) {
    await page.waitForTimeout(500);
    rates.push(Number(await page.textContent("#draw-rate")));
    latencies.push(parseFloat(await page.textContent("#latency")));
  }
  const frames = Number(await page.textContent("#frames-received")) - frames0;
  const seconds = (Date.now() - t0) / 1000;
  const median = (a) => [...a].sort((x, y) => x - y)[Math.floor(a.length / 2)];
  console.log("BENCH " + JSON.stringify({
    points: Number(await page.textContent("#point-count")),
    receivedPerSecond: frames / seconds,
    drawnPerSecondMedian: median(rates),
    latencyMsMedian: median(latencies),
    latencyMsMax: Math.max(...latencies),
  }));
} finally {
  await browser.close();
}
