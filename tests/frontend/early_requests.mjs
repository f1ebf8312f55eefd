// Runs index.html's inline script (the early requests) in a bare context for the pytest test next to this file.
// stdin: JSON [{hash, innerWidth, token}, ...]; stdout: JSON [{fetched, answers, read}, ...]: what the script fetched
// for each address (in order, with the Authorization header it sent, if any), the URLs it keeps answers for, and
// those answers as api.js reads them (each fetch answers 200 with the body "body of <url>").
import { readFileSync } from "node:fs";
import vm from "node:vm";

const html = readFileSync(new URL("../../frontend_static/index.html", import.meta.url), "utf8");
const inline = [...html.matchAll(/<script>([\s\S]*?)<\/script>/g)].map((m) => m[1]);
if (inline.length !== 1) throw new Error(`index.html has ${inline.length} inline scripts, not 1`);
const script = new vm.Script(inline[0], { filename: "index.html" });

const cases = JSON.parse(readFileSync(0, "utf8"));
const results = cases.map(async ({ hash, innerWidth, token }) => {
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
      return Promise.resolve({ status: 200, ok: true, text: () => Promise.resolve(`body of ${url}`) });
    },
  };
  script.runInNewContext(context);
  const answers = window.rewardlabEarlyAnswers;
  // Each answer as api.js reads it: {status, ok, text()}, its body already read.
  const read = answers
    ? await Promise.all([...answers].map(async ([url, answer]) => {
        const { status, ok, text } = await answer;
        return { url, status, ok, text: text() };
      }))
    : null;
  return { fetched, answers: read && read.map((answer) => answer.url), read };
});
process.stdout.write(JSON.stringify(await Promise.all(results)));
