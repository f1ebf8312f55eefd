// Runs index.html's inline script (the early requests) in a bare context for the pytest test next to this file.
// stdin: JSON [{hash, innerWidth, token}, ...]; stdout: JSON [[url, ...], ...]: what the script fetched for each
// address (in order), with the Authorization header it sent, if any.
import { readFileSync } from "node:fs";
import vm from "node:vm";

const html = readFileSync(new URL("../../frontend_static/index.html", import.meta.url), "utf8");
const inline = [...html.matchAll(/<script>([\s\S]*?)<\/script>/g)].map((m) => m[1]);
if (inline.length !== 1) throw new Error(`index.html has ${inline.length} inline scripts, not 1`);
const script = new vm.Script(inline[0], { filename: "index.html" });

const cases = JSON.parse(readFileSync(0, "utf8"));
const results = cases.map(({ hash, innerWidth, token }) => {
  const fetched = [];
  const window = {
    innerWidth,
    devicePixelRatio: 1,
    localStorage: { getItem: (key) => (key === "rewardlab.token" ? token : null) },
  };
  const context = {
    window,
    location: { hash },
    URLSearchParams, // node's, not a JavaScript built-in: the context's own Map, Set, Number and Math serve
    fetch: (url, { headers }) => {
      fetched.push({ url, authorization: headers.Authorization ?? null });
      return Promise.resolve(null);
    },
  };
  script.runInNewContext(context);
  const answers = window.rewardlabEarlyAnswers;
  return { fetched, answers: answers ? [...answers.keys()] : null };
});
process.stdout.write(JSON.stringify(results));
