// Drive the headset page in Debian's headless chromium with IWER in place of a headset:
//   node drive_page.cjs CONFIG.json  (CONFIG: url, capture, room?, screenshot?, settleMs,
//   query?, paced?: replay at the capture's rate rather than one frame per XR frame,
//   displayHz?: XR frames held to this rate, as a headset's display would, gestures?)
// It loads URL?emulate&hold, loads the room (if any) for mesh detection, enters XR,
// replays the capture one recorded frame per XR frame, waits for the session to end and
// the last commands to arrive, and prints what the page saw as one JSON line.
// With `gestures` in place of a capture it moves IWER's own emulated hands instead (its
// XRHandInput: position, orientation, pinch value), one row per XR frame: [right pinch
// point xyz, right pinching 0/1, left pinch point xyz, left pinching 0/1] in local-floor,
// each hand upright (identity orientation); then it clicks the page's Register control
// and waits for the registration's reply. A pinch point is where IWER's pinch pose puts
// the midpoint of the thumb and index tips; each hand is placed so that it lands there.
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
  let out = null;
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
    if (config.gestures) {
      out = await gestures(page, config);
      out.logs = logs.slice(0, 50);
      process.stdout.write(JSON.stringify(out) + '\n');
      return;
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
    out = await page.evaluate(() => ({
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

// The midpoint of the thumb and index tips in IWER's pinch pose, in the hand's target-ray
// space: the left hand's as configured, the right hand's mirrored in x (as IWER mirrors it).
async function pinchMidpoints() {
  const file = path.join(pageDir, 'node_modules', 'iwer', 'lib', 'device', 'configs', 'hand',
    'pinch.js');
  const { pinchHandPose } = await import(file);
  const at = (name) => pinchHandPose.jointTransforms[name].offsetMatrix.slice(12, 15);
  const [t, i] = [at('thumb-tip'), at('index-finger-tip')];
  const left = [0, 1, 2].map((k) => (t[k] + i[k]) / 2);
  return { left, right: [-left[0], left[1], left[2]] };
}

async function gestures(page, config) {
  const mid = await pinchMidpoints();
  await page.evaluate(([rows, mid, displayHz]) => {
    const { device } = window.hgcliEmulation;
    if (displayHz) window.hgcliEmulation.pace(displayHz);
    const place = (hand, row, m) => {
      hand.position.set(row[0] - m[0], row[1] - m[1], row[2] - m[2]);
      hand.quaternion.set(0, 0, 0, 1);
      hand.updatePinchValue(row[3]);
    };
    let k = 0;
    window.hgcliGestures = { done: false, placed: null };
    // IWER applies what is set here at the next XR frame's start
    window.hgcli.beforeFrame = () => {
      if (k < rows.length) {
        place(device.hands.right, rows[k].slice(0, 4), mid.right);
        place(device.hands.left, rows[k].slice(4, 8), mid.left);
        k += 1;
      } else if (k === rows.length) {
        k += 1;              // the last row's frame is the one after it was set
      } else {
        window.hgcliGestures.done = true;
      }
      return true;
    };
    window.hgcli.hold = false;
  }, [config.gestures, mid, config.displayHz || 0]);
  await page.waitForFunction(() => window.hgcliGestures.done, null,
    { timeout: config.timeoutMs || 120000, polling: 100 });
  const placed = await page.evaluate(() => window.hgcli.basePose());
  // IWER's emulated view lies over the page's DOM, so a pointer click would land on it; a
  // headset presses the control through its DOM overlay, which fires the same click
  await page.dispatchEvent('#register', 'click');
  await page.waitForFunction(() => window.hgcli.status.registration !== null, null,
    { timeout: config.timeoutMs || 300000, polling: 200 });
  await page.waitForTimeout(300);
  return page.evaluate((p) => ({ status: window.hgcli.status, placed: p,
    snapped: window.hgcli.basePose() }), placed);
}
