// Validate glTF/GLB files with the Khronos glTF validator; prints one JSON report summary per file.
// Usage: node scripts/validate_gltf.mjs FILE...   (the validator is installed by scripts/bootstrap.sh)
import { readFile } from "node:fs/promises";
import { createRequire } from "node:module";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";

const root = join(dirname(fileURLToPath(import.meta.url)), "..");
const require = createRequire(join(root, ".tools", "node", "package.json"));
const validator = require("gltf-validator");

let failed = 0;
for (const path of process.argv.slice(2)) {
  const report = await validator.validateBytes(new Uint8Array(await readFile(path)));
  const issues = report.issues;
  console.log(JSON.stringify({
    file: path, errors: issues.numErrors, warnings: issues.numWarnings, infos: issues.numInfos,
    messages: issues.messages.filter((m) => m.severity <= 1).map((m) => `${m.code}: ${m.message} (${m.pointer ?? ""})`),
  }));
  if (issues.numErrors > 0) failed += 1;
}
process.exit(failed ? 1 : 0);
