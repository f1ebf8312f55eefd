// Calls functions of one of the dashboard's pure ES modules for the pytest tests next to this file.
// argv[2]: the module, relative to frontend_static/ ("stats.js", "chartSpecs.js").
// stdin: JSON [[functionName, [arg, ...]], ...] (null for the arguments: the export's value, not a call);
// stdout: JSON [result, ...]. In both, the strings "NaN",
// "Infinity" and "-Infinity" stand for those numbers (JSON has none); in the arguments {"$map": [[key, value],
// ...]} stands for a Map; in the results a function is the string "<function>" (a uPlot hook, say).
import { readFileSync } from "node:fs";

const NON_FINITE = { NaN: NaN, Infinity: Infinity, "-Infinity": -Infinity };
const module = await import(new URL(`../../frontend_static/${process.argv[2]}`, import.meta.url));
const calls = JSON.parse(readFileSync(0, "utf8"), (_key, value) => {
  if (typeof value === "string" && Object.hasOwn(NON_FINITE, value)) return NON_FINITE[value];
  if (value && typeof value === "object" && Object.hasOwn(value, "$map")) return new Map(value.$map);
  return value;
});
const results = calls.map(([name, args]) => {
  if (args === null) {
    if (!Object.hasOwn(module, name)) throw new Error(`${process.argv[2]} exports no ${name}`);
    return module[name];
  }
  if (typeof module[name] !== "function") throw new Error(`${process.argv[2]} has no function ${name}`);
  return module[name](...args);
});
const encode = (_key, value) => {
  if (typeof value === "number" && !Number.isFinite(value)) return String(value);
  if (typeof value === "function") return "<function>";
  return value;
};
process.stdout.write(JSON.stringify(results, encode));
