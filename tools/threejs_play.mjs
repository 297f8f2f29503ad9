// Play a glTF 2.0 binary in three.js, in headless Chromium, and print what three.js shows at the times asked for.
// Usage: node tools/threejs_play.mjs FILE.glb [--vertices I,J,...] T1 [T2 ...]
//   (install first: npm install --prefix tools; Chromium is FACEPUPPET_CHROMIUM, else /usr/bin/chromium)
// Serves the file and a page that imports three (tools/node_modules/three, through an import map) from a static
// HTTP server on 127.0.0.1 (an ephemeral port; nothing else is listened on or fetched), loads the file with
// GLTFLoader, makes an AnimationMixer for its first clip, played once and held at its end, and for each time T
// sets the mixer there (mixer.setTime) and reads every morphed object's morphTargetInfluences, the world
// positions three.js gives the listed vertices of each morphed mesh (Mesh.getVertexPosition: the morph targets
// applied on the CPU, as the GPU does) and every node's world matrix.
// Prints one JSON object on stdout; exit status 0, else 1 with one line on stderr (2 for a usage error).
import { readFile } from "node:fs/promises";
import { createServer } from "node:http";
import { dirname, extname, join, resolve, sep } from "node:path";
import { fileURLToPath } from "node:url";
import puppeteer from "puppeteer-core";

const TIMEOUT_MS = 90_000;
const THREE_DIR = join(dirname(fileURLToPath(import.meta.url)), "node_modules", "three");
const SERVED = ["build", join("examples", "jsm")]; // the parts of three the page may import
const TYPES = { ".js": "text/javascript", ".html": "text/html; charset=utf-8", ".glb": "model/gltf-binary" };

const PAGE = `<!doctype html>
<meta charset="utf-8">
<title>facepuppet: three.js playback</title>
<link rel="icon" href="data:,">
<script type="importmap">
{"imports": {"three": "/three/build/three.module.js", "three/addons/": "/three/examples/jsm/"}}
</script>
<script type="module">
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";

const INTERPOLATION = { [THREE.InterpolateDiscrete]: "STEP", [THREE.InterpolateLinear]: "LINEAR" };

window.play = async (times, vertices) => {
  const gltf = await new GLTFLoader().loadAsync("/take.glb");
  const scene = gltf.scene;
  const clip = gltf.animations[0];
  if (!clip) throw new Error("the file has no animation");
  const mixer = new THREE.AnimationMixer(scene);
  const action = mixer.clipAction(clip);
  action.setLoop(THREE.LoopOnce, 1);
  action.clampWhenFinished = true; // the last key holds at the clip's end, as a player shows it
  const morphed = [];
  const nodes = [];
  scene.traverse((o) => {
    nodes.push(o);
    if (o.morphTargetInfluences) morphed.push(o);
  });
  for (const o of morphed) {
    const count = o.isMesh ? o.geometry.attributes.position.count : 0;
    const bad = o.isMesh ? vertices.find((j) => !(j >= 0 && j < count)) : undefined;
    if (bad !== undefined) throw new Error(o.name + " has " + count + " vertices, not vertex " + bad);
  }
  const out = {
    three: THREE.REVISION,
    times,
    vertices,
    clip: {
      name: clip.name,
      duration: clip.duration,
      count: gltf.animations.length,
      tracks: clip.tracks.map((t) => ({
        name: t.name,
        interpolation: INTERPOLATION[t.getInterpolation()] ?? String(t.getInterpolation()),
        keys: t.times.length,
      })),
    },
    meshes: morphed.map((o) => ({
      name: o.name,
      type: o.type,
      dictionary: o.morphTargetDictionary ?? null,
      influences: [],
      positions: [],
    })),
    nodes: nodes.map((o) => ({ name: o.name, type: o.type, matrixWorld: [] })),
  };
  const v = new THREE.Vector3();
  for (const t of times) {
    action.reset().play(); // a held (paused) action would not move on setTime
    mixer.setTime(t);
    scene.updateMatrixWorld(true);
    morphed.forEach((o, i) => {
      out.meshes[i].influences.push(Array.from(o.morphTargetInfluences));
      if (o.isMesh) {
        out.meshes[i].positions.push(
          vertices.map((j) => o.getVertexPosition(j, v).applyMatrix4(o.matrixWorld).toArray()),
        );
      }
    });
    nodes.forEach((o, i) => out.nodes[i].matrixWorld.push(o.matrixWorld.toArray()));
  }
  return out;
};
window.ready = true;
</script>
`;

function fail(message, status = 1) {
  console.error(`threejs_play: ${String(message).split("\n")[0]}`);
  process.exit(status);
}

function parseArgs(argv) {
  const [glb, ...rest] = argv;
  let vertices = [];
  const times = [];
  for (let i = 0; i < rest.length; i++) {
    if (rest[i] === "--vertices") {
      vertices = (rest[++i] ?? "").split(",").filter((s) => s !== "").map(Number);
      if (vertices.some((j) => !Number.isInteger(j))) fail(`--vertices wants integers, not ${rest[i]}`, 2);
    } else {
      const t = Number(rest[i]);
      if (rest[i] === "" || !Number.isFinite(t)) fail(`a time must be a number of seconds, not ${rest[i]}`, 2);
      times.push(t);
    }
  }
  if (!glb || times.length === 0) fail("usage: node tools/threejs_play.mjs FILE.glb [--vertices I,J,...] T1 [T2 ...]", 2);
  return { glb, times, vertices };
}

async function body(url, glb) {
  if (url === "/" || url === "/index.html") return [TYPES[".html"], Buffer.from(PAGE)];
  if (url === "/take.glb") return [TYPES[".glb"], glb];
  if (url.startsWith("/three/")) {
    const file = resolve(THREE_DIR, decodeURIComponent(url.slice("/three/".length)));
    if (SERVED.some((part) => file.startsWith(join(THREE_DIR, part) + sep)) && TYPES[extname(file)]) {
      return [TYPES[extname(file)], await readFile(file)];
    }
  }
  return null;
}

function serve(glb) {
  const server = createServer((req, res) => {
    const url = new URL(req.url, "http://127.0.0.1").pathname;
    body(url, glb).then(
      (found) => {
        if (!found) {
          res.writeHead(404).end();
          return;
        }
        res.writeHead(200, { "Content-Type": found[0], "Content-Length": found[1].length, "Cache-Control": "no-store" });
        res.end(found[1]);
      },
      () => res.writeHead(404).end(),
    );
  });
  return new Promise((ok, bad) => {
    server.once("error", bad);
    server.listen(0, "127.0.0.1", () => ok(server));
  });
}

async function play({ glb, times, vertices }, state) {
  const bytes = await readFile(glb).catch((err) => {
    throw new Error(`${glb}: ${err.message}`);
  });
  state.server = await serve(bytes);
  const { port } = state.server.address();
  const executablePath = process.env.FACEPUPPET_CHROMIUM || "/usr/bin/chromium";
  state.launching = puppeteer.launch({
    executablePath,
    headless: true,
    args: ["--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"],
    timeout: TIMEOUT_MS,
  });
  state.browser = await state.launching;
  const page = await state.browser.newPage();
  const problems = [];
  page.on("pageerror", (err) => problems.push(`page error: ${err.message}`));
  page.on("requestfailed", (req) => problems.push(`request failed: ${req.url()}`));
  page.on("response", (res) => {
    if (res.status() >= 400) problems.push(`HTTP ${res.status()} for ${res.url()}`);
  });
  page.on("console", (msg) => {
    if (msg.type() === "error") problems.push(`console: ${msg.text()}`);
  });
  await page.goto(`http://127.0.0.1:${port}/`, { waitUntil: "load", timeout: TIMEOUT_MS });
  try {
    await page.waitForFunction("window.ready === true", { timeout: 30_000 });
  } catch (err) {
    throw new Error(problems[0] ?? `the page did not load three.js: ${err.message}`);
  }
  try {
    return await page.evaluate((t, v) => window.play(t, v), times, vertices);
  } catch (err) {
    throw new Error(problems[0] ? `${err.message} (${problems[0]})` : err.message);
  }
}

async function close(state) {
  if (!state.browser && state.launching) {
    // timed out while Chromium was starting: wait a little for it, to close it (puppeteer kills it at exit anyway)
    const settle = state.launching.then((b) => (state.browser = b)).catch(() => {});
    await Promise.race([settle, new Promise((ok) => setTimeout(ok, 5_000))]);
  }
  if (state.browser) await state.browser.close().catch(() => state.browser.process()?.kill("SIGKILL"));
  if (state.server) {
    state.server.closeAllConnections();
    await new Promise((ok) => state.server.close(() => ok()));
  }
}

const args = parseArgs(process.argv.slice(2));
const state = {};
let result;
let error;
let timer;
try {
  const timeout = new Promise((_, bad) => {
    timer = setTimeout(() => bad(new Error(`no answer from three.js in ${TIMEOUT_MS / 1000} s`)), TIMEOUT_MS);
  });
  result = await Promise.race([play(args, state), timeout]);
} catch (err) {
  error = err;
} finally {
  clearTimeout(timer);
  await close(state);
}
if (error) fail(error.message ?? error);
process.stdout.write(JSON.stringify(result) + "\n");
