// Imports the vendored uPlot with Intl's constructors counted, and prints what it made at import and on use.
// A zone other than UTC, which uPlot's tzDate answers without reading the local zone.
process.env.TZ = "America/New_York";
const made = { NumberFormat: 0, DateTimeFormat: 0 };
for (const name of Object.keys(made)) {
  const original = Intl[name];
  Intl[name] = new Proxy(original, {
    construct(target, args) {
      made[name] += 1;
      return Reflect.construct(target, args);
    },
  });
}
const { default: uPlot } = await import(new URL("../../frontend_static/vendor/uplot/uPlot.esm.js", import.meta.url));
const atImport = { ...made };
const formatted = uPlot.fmtNum(1234567.5);
const date = new Date(Date.UTC(2026, 0, 2, 3, 4, 5));
const sameDate = uPlot.tzDate(date, process.env.TZ).getTime() === date.getTime();
uPlot.fmtNum(1);
uPlot.tzDate(date, process.env.TZ);
process.stdout.write(JSON.stringify({ atImport, afterUse: made, formatted, sameDate }));
