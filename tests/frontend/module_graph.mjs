// V8's own view of ES modules, for tests/frontend/test_dashboard_bundle.py: for each module named on stdin (JSON, paths
// relative to the folder argv[2]), its static import specifiers and its export names, linked but never run
// (so only the names: reading a value before evaluation is an error).
import { readFileSync } from "node:fs";
import vm from "node:vm";
import path from "node:path";
const root = process.argv[2];
const names = JSON.parse(readFileSync(0, "utf8"));
const cache = new Map();
const context = vm.createContext({});
function moduleOf(name) {
  if (!cache.has(name)) {
    const text = readFileSync(path.join(root, name), "utf8");
    cache.set(name, new vm.SourceTextModule(text, { identifier: name, context }));
  }
  return cache.get(name);
}
const out = {};
for (const name of names) {
  const m = moduleOf(name);
  if (m.status === "unlinked") await m.link((specifier, referencing) => moduleOf(path.posix.normalize(path.posix.join(path.posix.dirname(referencing.identifier), specifier))));
  out[name] = { imports: m.dependencySpecifiers, exports: Object.getOwnPropertyNames(m.namespace).sort() };
}
process.stdout.write(JSON.stringify(out));
