// A scenario for dom.js's holdUntilReady, run by node for test_hold_until_ready.py: events before and after
// the page is ready; stdout: JSON of what the handler saw, and when.
const { holdUntilReady } = await import(new URL("../../frontend_static/dom.js", import.meta.url));

const seen = [];
let ready = false;
const gate = holdUntilReady((event) => seen.push({ event, whileReady: ready }));
gate.handle("queued");
gate.handle("running");
gate.handle("finished");
const beforeReady = seen.length;
ready = true;
gate.ready();
gate.handle("deleted");
gate.ready(); // a second call replays nothing again

process.stdout.write(JSON.stringify({ beforeReady, seen }));
