// Validate glTF/GLB files with the Khronos validator; prints one JSON object per file (one line each).
// usage: node validate.js FILE...   (external .bin/.png of a .gltf are read relative to it)
const fs = require("fs");
const path = require("path");
const validator = require("gltf-validator");

async function check(file) {
  const buf = new Uint8Array(fs.readFileSync(file));
  const dir = path.dirname(file);
  const opts = {
    uri: path.basename(file),
    maxIssues: 100,
    externalResourceFunction: (uri) => new Promise((resolve, reject) => {
      const p = path.resolve(dir, decodeURIComponent(uri));
      if (!p.startsWith(path.resolve(dir) + path.sep)) { reject("outside the asset folder"); return; }
      fs.readFile(p, (err, data) => (err ? reject(err.toString()) : resolve(new Uint8Array(data))));
    }),
  };
  const report = await validator.validateBytes(buf, opts);
  const is = report.issues;
  return { file, errors: is.numErrors, warnings: is.numWarnings, infos: is.numInfos,
           messages: is.messages.map((m) => ({ code: m.code, severity: m.severity, pointer: m.pointer, message: m.message })) };
}

(async () => {
  for (const f of process.argv.slice(2)) {
    try { console.log(JSON.stringify(await check(f))); }
    catch (e) { console.log(JSON.stringify({ file: f, errors: 1, warnings: 0, infos: 0, messages: [{ code: "CRASH", message: String(e) }] })); }
  }
})();
