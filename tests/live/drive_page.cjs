// Drive the headset page in Debian's headless chromium with IWER in place of a headset:
//   node drive_page.cjs CONFIG.json  (CONFIG: url, capture, room?, screenshot?, settleMs,
//   query?, paced?: replay at the capture's rate rather than one frame per XR frame,
//   displayHz?: XR frames held to this rate, as a headset's display would)
// It loads URL?emulate&hold, loads the room (if any) for mesh detection, enters XR,
// replays the capture one recorded frame per XR frame, waits for the session to end and
// the last commands to arrive, and prints what the page saw as one JSON line.
// playwright-core comes from the page's own node_modules (HGCLI_PAGE_DIR).
const fs = require('fs');
const path = require('path');
const os = require('os');
const { createRequire } = require('module');

const pageDir = process.env.HGCLI_PAGE_DIR;
const { chromium } = createRequire(path.join(pageDir, 'package.json'))('playwright-core');
const config = JSON.parse(fs.readFileSync(process.argv[2], 'utf8'));

const FLAGS = ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic',
  '--no-first-run', '--disable-background-networking', '--disable-component-update',
  '--disable-sync', '--use-angle=swiftshader', '--enable-unsafe-swiftshader'];

(async () => {
  const profile = fs.mkdtempSync(path.join(os.tmpdir(), 'hgcli-chromium-'));
  const browser = await chromium.launchPersistentContext(profile, {
    executablePath: process.env.HGCLI_CHROMIUM || '/usr/bin/chromium',
    headless: true, args: [...FLAGS, ...(config.extraFlags || [])],
    viewport: config.viewport || { width: 960, height: 640 },
  });
  try {
    const page = browser.pages()[0] || await browser.newPage();
    const logs = [];
    process.on('exit', () => { if (process.exitCode) console.error(logs.join('\n')); });
    page.on('console', (m) => logs.push(`${m.type()}: ${m.text()}`));
    page.on('pageerror', (e) => logs.push(`pageerror: ${e.message}`));
    // config.query: more of the page's URL switches (the benchmark's ?mainlink, ?drawroom)
    await page.goto(`${config.url}?emulate&hold${config.nodraw ? '&nodraw' : ''}`
      + `${config.query ? `&${config.query}` : ''}`);
    await page.waitForFunction(() => window.hgcli && window.hgcliEmulation);
    await page.evaluate(() => window.hgcli.ready);
    if (config.pageSettings) await page.evaluate((s) => Object.assign(window.hgcli, s), config.pageSettings);
    await page.waitForFunction(() => window.hgcli.status.role === 'driver');
    if (config.room) await page.evaluate((room) => window.hgcliEmulation.loadRoom(room), config.room);
    await page.click('#enter');
    try {
      await page.waitForFunction(() => window.hgcli.referenceSpace() !== null, null,
        { timeout: 20000 });
    } catch (err) {
      const errors = await page.evaluate(() => window.hgcli.status.errors);
      throw new Error(`XR did not start: ${errors.join('; ')}\n${logs.join('\n')}`);
    }
    const t0 = Date.now();
    await page.evaluate(([capture, paced, displayHz]) => {
      if (displayHz) window.hgcliEmulation.pace(displayHz);
      window.hgcliEmulation.replay(capture, window.hgcli.referenceSpace(), { paced });
      window.hgcli.beforeFrame = (t, f) => window.hgcliEmulation.beforeFrame(t, f);
      window.hgcli.hold = false;
    }, [config.capture, !!config.paced, config.displayHz || 0]);
    if (config.screenshotAfterFrames) {
      // Held (frames not streamed, the replay paused) while the picture is taken.
      await page.waitForFunction((n) => {
        if (window.hgcli.status.framesSent < n) return false;
        window.hgcli.hold = true;
        return true;
      }, config.screenshotAfterFrames, { timeout: 120000, polling: 'raf' });
      await page.waitForTimeout(300);
      await page.screenshot({ path: config.screenshotMid });
      await page.evaluate(() => { window.hgcli.hold = false; });
    }
    await page.waitForFunction(() => !window.hgcliEmulation.replaying, null,
      { timeout: config.timeoutMs || 120000, polling: 100 });
    const replayMs = Date.now() - t0;
    await page.waitForTimeout(config.settleMs || 1500);
    if (config.screenshot) await page.screenshot({ path: config.screenshot });
    const out = await page.evaluate(() => ({
      status: window.hgcli.status, angles: window.hgcli.hologramAngles(),
    }));
    out.replayMs = replayMs;
    out.logs = logs.slice(0, 50);
    process.stdout.write(JSON.stringify(out) + '\n');
  } finally {
    await browser.close();
    fs.rmSync(profile, { recursive: true, force: true });
  }
})().catch((err) => { console.error(err.stack || String(err)); process.exit(1); });
