// Validate a glTF 2.0 asset (.glb or .gltf) with the Khronos glTF validator and print its JSON report.
// Usage: node tools/gltf_validate.mjs FILE.glb   (install first: npm install --prefix tools)
// Exit status: 0 when the report has no errors, 1 when it has errors, 2 when the file cannot be read or parsed.
import { readFile } from "node:fs/promises";
import { basename } from "node:path";
import validator from "gltf-validator";

const path = process.argv[2];
if (!path) {
  console.error("usage: node tools/gltf_validate.mjs FILE.glb");
  process.exit(2);
}

let bytes;
try {
  bytes = new Uint8Array(await readFile(path));
} catch (err) {
  console.error(`gltf_validate: ${path}: ${err.message}`);
  process.exit(2);
}

try {
  const report = await validator.validateBytes(bytes, { uri: basename(path), maxIssues: 0, writeTimestamp: false });
  console.log(JSON.stringify(report, null, 2));
  process.exit(report.issues.numErrors > 0 ? 1 : 0);
} catch (err) {
  console.error(`gltf_validate: ${path}: ${err}`);
  process.exit(2);
}
