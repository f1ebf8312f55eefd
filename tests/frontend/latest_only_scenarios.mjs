// Scenarios for dom.js's latestOnly, run by node for test_latest_only.py. Each fetch reads a counter (the
// "store") when it starts and answers later; stdout: JSON {scenario: what the page would hold, ...}.
const { latestOnly } = await import(new URL("../../frontend_static/dom.js", import.meta.url));

const tick = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

async function eventsDuringASlowFetch() {
  // The store changes 3 times while the first fetch is in flight; answers are slower the earlier they began.
  let store = 0;
  let shown = null;
  const starts = [];
  const refetch = latestOnly(async () => {
    const seen = store;
    starts.push(seen);
    await tick(seen === 0 ? 60 : 5);
    shown = seen;
  });
  refetch();
  let last;
  for (let i = 0; i < 3; i += 1) {
    await tick(5);
    store += 1;
    last = refetch(); // a status event: refetch (the promise of the run queued behind the first)
  }
  await last;
  await tick(80); // long enough for any stray, older answer to land
  return { shown, store, starts };
}

async function aFailedFetchDoesNotStopTheNext() {
  let calls = 0;
  const refetch = latestOnly(async () => {
    calls += 1;
    if (calls === 1) throw new Error("offline");
  });
  const first = refetch().catch((error) => error.message);
  const second = refetch();
  return { first: await first, second: (await second) ?? "ok", calls };
}

process.stdout.write(
  JSON.stringify({
    eventsDuringASlowFetch: await eventsDuringASlowFetch(),
    aFailedFetchDoesNotStopTheNext: await aFailedFetchDoesNotStopTheNext(),
  }),
);
