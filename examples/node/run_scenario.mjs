// Drive one lightloop bench test case from Node.js (18+) with its built-in fetch; no packages.
//
//   node examples/node/run_scenario.mjs BASE_URL TESTCASE [STEP_SECONDS]
//
// The same room-level daylight dimmer as examples/shell/run_scenario.sh: every fixture
// channel gets one level L, after each reading L <- clip(L + 0.5 (Ybar_sp - Ybar) / Ybar_sp,
// 0, 1) (Ybar: the mean sensor reading S*_y, Ybar_sp: the mean of their setpoints). BOPTEST's
// client loop: select, initialize, set the step, advance until the payload is empty, KPIs,
// stop. LIGHTLOOP_TOKEN: the bearer token of a server started with --token-file. The last
// line printed is the KPI payload as JSON.
const [base, testcase, step] = process.argv.slice(2);
if (!base || !testcase) {
  console.error("usage: node run_scenario.mjs BASE_URL TESTCASE [STEP_SECONDS]");
  process.exit(2);
}
const headers = { "Content-Type": "application/json" };
if (process.env.LIGHTLOOP_TOKEN) headers.Authorization = `Bearer ${process.env.LIGHTLOOP_TOKEN}`;

async function call(method, route, body) {
  const r = await fetch(base + route, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  const data = await r.json();
  if (r.status !== 200) throw new Error(`${method} ${route}: HTTP ${r.status}: ${data.message ?? JSON.stringify(data)}`);
  return data;
}

try {
  const { testid } = await call("POST", `/testcases/${testcase}/select`);
  console.error(`test run ${testid} of ${testcase}`);
  const meas = (await call("GET", `/measurements/${testid}`)).payload;
  const uNames = Object.keys((await call("GET", `/inputs/${testid}`)).payload).filter((k) => k.endsWith("_u"));
  const yNames = Object.keys(meas).filter((k) => /_[rgb]_y$/.test(k));
  const sp = yNames.reduce((s, k) => s + meas[k].Setpoint, 0) / yNames.length;
  let y = (await call("PUT", `/initialize/${testid}`, { start_time: 0, warmup_period: 0 })).payload;
  if (step) await call("PUT", `/step/${testid}`, { step: Number(step) });
  let level = 0.5;
  let n = 0;
  while (Object.keys(y).length > 0) {
    const ybar = yNames.reduce((s, k) => s + y[k], 0) / yNames.length;
    level = Math.min(1, Math.max(0, level + (0.5 * (sp - ybar)) / sp));
    const body = {};
    for (const u of uNames) {
      body[u] = level;
      body[u.replace(/_u$/, "_activate")] = 1;
    }
    y = (await call("POST", `/advance/${testid}`, body)).payload;
    n += 1;
  }
  console.error(`${n} advance calls; last level ${level}`);
  const kpi = (await call("GET", `/kpi/${testid}`)).payload;
  await call("PUT", `/stop/${testid}`);
  console.log(JSON.stringify(kpi));
} catch (e) {
  console.error(`run_scenario.mjs: ${e.message}`);
  process.exit(1);
}
