// Open the Rerun web viewer in headless Chromium, wait for the wasm app, screenshot, dump what the page exposes.
// usage: node rerun_screenshot.js URL OUT.png WAIT_MS   (NODE_PATH must reach playwright-core)
const { chromium } = require("playwright-core");
(async () => {
  const [url, out, waitMs] = process.argv.slice(2);
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    headless: true,
    args: ["--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader", "--ignore-gpu-blocklist",
           "--force-renderer-accessibility"],
  });
  const page = await browser.newPage({ viewport: { width: 1600, height: 1000 } });
  const logs = [];
  page.on("console", (m) => logs.push(m.text()));
  await page.goto(url, { waitUntil: "load", timeout: 120000 });
  await page.waitForTimeout(Number(waitMs || 30000));
  await page.screenshot({ path: out, timeout: 180000 });
  if (process.env.FILTER) {  // optional: type a filter into the streams panel search, for a person to look at
    await page.mouse.click(Number(process.env.FILTER_X || 158), Number(process.env.FILTER_Y || 795));
    await page.waitForTimeout(1000);
    await page.mouse.click(80, 795);  // into the search field that opened
    await page.waitForTimeout(500);
    for (const ch of process.env.FILTER) { await page.keyboard.press(ch); await page.waitForTimeout(100); }
    await page.waitForTimeout(3000);
    await page.screenshot({ path: out.replace(/\.png$/, "-filter.png") });
  }
  let tree = null;
  try {
    const cdp = await page.context().newCDPSession(page);
    const ax = await cdp.send("Accessibility.getFullAXTree");
    tree = ax.nodes.map((n) => (n.name && n.name.value) || "").filter((s) => s);
  } catch (e) { tree = ["<no ax tree: " + e + ">"]; }
  console.log(JSON.stringify({ text: await page.evaluate(() => document.body.innerText), ax: tree, logs: logs.slice(-30) }));
  await browser.close();
})().catch((e) => { console.error(String(e)); process.exit(1); });
