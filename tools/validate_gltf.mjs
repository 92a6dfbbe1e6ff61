// Validate a .glb/.gltf file with the Khronos glTF-Validator; print its report as JSON.
// Usage: node tools/validate_gltf.mjs FILE
import { readFile } from "node:fs/promises";
import validator from "gltf-validator";

const path = process.argv[2];
const data = new Uint8Array(await readFile(path));
const report = await validator.validateBytes(data, { maxIssues: 1000, writeTimestamp: false });
process.stdout.write(JSON.stringify(report));
