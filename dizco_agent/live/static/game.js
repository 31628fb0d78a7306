// DiZCo live play: draws the kitchen the server sends each tick and sends the player's keys.
// Plain JS on a <canvas>, drawn procedurally in tile units (0..1 per grid square) so that it is
// sharp at any size and needs no image files or build step.
"use strict";
(() => {
  const T = 80;                                     // pixels per tile before device scaling
  const DIRS = [[0, -1], [0, 1], [1, 0], [-1, 0]];  // N S E W, as the server's Direction
  const STAY = 4, INTERACT = 5;
  const KEYS = { ArrowUp: 0, ArrowDown: 1, ArrowRight: 2, ArrowLeft: 3, w: 0, s: 1, d: 2, a: 3,
                 W: 0, S: 1, D: 2, A: 3, " ": INTERACT, Spacebar: INTERACT };
  const ARROWS = ["↑", "↓", "→", "←", "·", "★"];
  const C = {
    floor: ["#e2d6be", "#d8cbb2"], grout: "#beb096", wood: "#b88048", woodLight: "#d09a60", woodDark: "#744c28",
    crate: "#96623a", crateIn: "#462c16", pot: "#46484e", potRim: "#a0a2aa", potIn: "#242529",
    onion: "#eec050", onionDark: "#966424", tomato: "#de3228", tomatoDark: "#8c1814", leaf: "#3c9638",
    plate: "#f8f8f8", plateRim: "#b0b2bc", soupOnion: "#f09224", soupTomato: "#ce3a1e",
    serving: "#80848c", servingDark: "#545860", arrow: "#ffd63c", ink: "#241c18",
    chefs: ["#2864e0", "#24a840"], chefsDark: ["#143282", "#125c20"], skin: "#f6cca8", hair: "#603c24",
    hat: "#ffffff", hatShade: "#c4c6d2", cooking: "#faaa28", ready: "#28c846",
  };

  const $ = (id) => document.getElementById(id);
  const canvas = $("kitchen"), ctx = canvas.getContext("2d");
  const live = { status: "connecting", hello: null, frame: null, frames: 0, summary: null, errors: [], sent: 0 };
  window.dizco = live;   // read by the end-to-end test and handy in the console
  let ws = null;

  function setStatus(s, message) {
    live.status = s;
    document.body.dataset.status = s;
    if (message !== undefined) $("message").textContent = message;
    $("overlay").hidden = s === "playing";
    $("start").hidden = s !== "ready";
    $("again").hidden = !(s === "ended" || s === "closed" || s === "error");
  }

  // ---------------------------------------------------------------- drawing primitives (tile units)
  function tile(x, y, fn) {
    ctx.save();
    ctx.translate(x * T, y * T);
    ctx.scale(T, T);
    fn();
    ctx.restore();
  }
  function rect(x0, y0, x1, y1, fill, stroke, lw, r) {
    ctx.beginPath();
    ctx.roundRect ? ctx.roundRect(x0, y0, x1 - x0, y1 - y0, r || 0) : ctx.rect(x0, y0, x1 - x0, y1 - y0);
    if (fill) { ctx.fillStyle = fill; ctx.fill(); }
    if (stroke) { ctx.strokeStyle = stroke; ctx.lineWidth = lw || 0.02; ctx.stroke(); }
  }
  function circle(cx, cy, r, fill, stroke, lw) {
    ctx.beginPath();
    ctx.arc(cx, cy, r, 0, 2 * Math.PI);
    if (fill) { ctx.fillStyle = fill; ctx.fill(); }
    if (stroke) { ctx.strokeStyle = stroke; ctx.lineWidth = lw || 0.02; ctx.stroke(); }
  }
  function ellipse(cx, cy, rx, ry, fill, stroke, lw) {
    ctx.beginPath();
    ctx.ellipse(cx, cy, rx, ry, 0, 0, 2 * Math.PI);
    if (fill) { ctx.fillStyle = fill; ctx.fill(); }
    if (stroke) { ctx.strokeStyle = stroke; ctx.lineWidth = lw || 0.02; ctx.stroke(); }
  }
  function poly(pts, fill, stroke, lw) {
    ctx.beginPath();
    pts.forEach(([x, y], i) => (i ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
    ctx.closePath();
    if (fill) { ctx.fillStyle = fill; ctx.fill(); }
    if (stroke) { ctx.strokeStyle = stroke; ctx.lineWidth = lw || 0.02; ctx.stroke(); }
  }
  function text(s, x, y, size, fill, align) {
    ctx.font = `bold ${size}px system-ui, sans-serif`;
    ctx.textAlign = align || "center";
    ctx.textBaseline = "middle";
    ctx.lineWidth = size / 5;
    ctx.strokeStyle = C.ink;
    ctx.strokeText(s, x, y);
    ctx.fillStyle = fill;
    ctx.fillText(s, x, y);
  }

  // ---------------------------------------------------------------- items
  function onion(x, y, r) {
    circle(x, y, r, C.onion, C.onionDark, r * 0.18);
    ctx.beginPath(); ctx.moveTo(x, y - r); ctx.lineTo(x + r * 0.25, y - r * 1.45);
    ctx.strokeStyle = C.leaf; ctx.lineWidth = r * 0.25; ctx.stroke();
  }
  function tomato(x, y, r) {
    circle(x, y, r, C.tomato, C.tomatoDark, r * 0.18);
    circle(x - r * 0.35, y - r * 0.3, r * 0.22, "rgba(255,255,255,0.45)");
    poly([[x - r * 0.45, y - r * 0.85], [x, y - r * 0.6], [x + r * 0.45, y - r * 0.85], [x, y - r * 1.15]], C.leaf);
  }
  function ingredient(name, x, y, r) { (name === "tomato" ? tomato : onion)(x, y, r); }
  function soupColor(ings) {
    const t = ings.filter((n) => n === "tomato").length / Math.max(ings.length, 1);
    const a = [240, 146, 36], b = [206, 58, 30];
    return `rgb(${a.map((v, i) => Math.round(v + (b[i] - v) * t)).join(",")})`;
  }
  function plate(x, y, r) {
    ellipse(x, y, r, r * 0.8, C.plate, C.plateRim, r * 0.12);
    ellipse(x, y, r * 0.62, r * 0.48, null, C.plateRim, r * 0.06);
  }
  function item(it, x, y, s) {   // an object centred on (x, y), s = its size in tiles
    if (!it) return;
    ellipse(x, y + s * 0.42, s * 0.42, s * 0.12, "rgba(0,0,0,0.22)");
    if (it.name === "dish") plate(x, y, s * 0.45);
    else if (it.name === "soup") {
      plate(x, y, s * 0.47);
      ellipse(x, y, s * 0.32, s * 0.25, soupColor(it.ings || []), C.ink, s * 0.03);
      (it.ings || []).forEach((n, i) => ingredient(n, x + (i - 1) * s * 0.17, y - s * 0.02, s * 0.07));
    } else ingredient(it.name, x, y, s * 0.3);
  }

  // ---------------------------------------------------------------- terrain
  function counter() {
    rect(0, 0, 1, 1, C.woodDark);
    rect(0.03, 0.03, 0.97, 0.9, C.wood);
    rect(0.03, 0.03, 0.97, 0.08, C.woodLight);
    [0.34, 0.62].forEach((y) => rect(0.03, y, 0.97, y + 0.02, C.woodDark));
  }
  function crate(kind) {
    counter();
    rect(0.08, 0.1, 0.92, 0.88, C.crateIn, C.crate, 0.06, 0.05);
    [[0.3, 0.34], [0.7, 0.34], [0.5, 0.52], [0.28, 0.64], [0.72, 0.64]].forEach(([x, y]) => ingredient(kind, x, y, 0.13));
    rect(0.08, 0.74, 0.92, 0.88, C.crate, C.woodDark, 0.03);
  }
  function dishes() {
    counter();
    [0.66, 0.57, 0.48, 0.39].forEach((y) => ellipse(0.5, y, 0.33, 0.16, C.plate, C.plateRim, 0.03));
  }
  function serving(dir) {
    rect(0, 0, 1, 1, C.servingDark);
    rect(0.06, 0.06, 0.94, 0.94, C.serving, C.servingDark, 0.03, 0.08);
    const [dx, dy] = DIRS[dir], turn = ([x, y]) => [0.5 + (x - 0.5) * dx - (y - 0.5) * dy, 0.5 + (x - 0.5) * dy + (y - 0.5) * dx];
    poly([[0.2, 0.42], [0.55, 0.42], [0.55, 0.26], [0.84, 0.5], [0.55, 0.74], [0.55, 0.58], [0.2, 0.58]].map(turn), C.arrow, C.ink, 0.02);
  }
  function pot(soup, cookTime) {
    counter();
    ellipse(0.5, 0.5, 0.38, 0.36, "rgba(0,0,0,0.25)");
    rect(0.06, 0.39, 0.24, 0.49, C.pot, C.ink, 0.02, 0.03);
    rect(0.76, 0.39, 0.94, 0.49, C.pot, C.ink, 0.02, 0.03);
    circle(0.5, 0.44, 0.36, C.pot, C.ink, 0.025);
    circle(0.5, 0.44, 0.32, C.potRim);
    circle(0.5, 0.44, 0.27, C.potIn);
    if (!soup) return;
    const ings = soup.ings || [], cooking = soup.tick >= 0;
    if (cooking) circle(0.5, 0.44, 0.27, soupColor(ings));
    const slots = { 1: [[0.5, 0.44]], 2: [[0.41, 0.44], [0.59, 0.44]], 3: [[0.4, 0.37], [0.6, 0.37], [0.5, 0.54]] }[ings.length] || [];
    ings.forEach((n, i) => slots[i] && ingredient(n, slots[i][0], slots[i][1], cooking ? 0.075 : 0.095));
    if (!cooking) return;
    const frac = Math.min(soup.tick, cookTime) / Math.max(cookTime, 1);
    rect(0.1, 0.85, 0.9, 0.97, "#282828", null, 0, 0.03);
    rect(0.12, 0.87, 0.12 + 0.76 * frac, 0.95, soup.ready ? C.ready : C.cooking, null, 0, 0.02);
    if (soup.ready) {
      circle(0.8, 0.18, 0.15, C.ready, C.ink, 0.025);
      ctx.beginPath(); ctx.moveTo(0.73, 0.18); ctx.lineTo(0.78, 0.24); ctx.lineTo(0.88, 0.11);
      ctx.strokeStyle = "#fff"; ctx.lineWidth = 0.045; ctx.stroke();
    } else text(String(cookTime - soup.tick), 0.5, 0.44, 0.3, "#fff");
  }

  // ---------------------------------------------------------------- chefs
  function chef(p, index, isYou) {
    const [fx, fy] = DIRS[p.dir], color = C.chefs[index], dark = C.chefsDark[index];
    ellipse(0.5, 0.88, 0.3, 0.08, "rgba(0,0,0,0.25)");
    rect(0.24, 0.55, 0.76, 0.92, color, dark, 0.03, 0.14);
    rect(0.44, 0.58, 0.56, 0.9, "rgba(255,255,255,0.25)");
    circle(0.5, 0.44, 0.16, p.dir === 0 ? C.hair : C.skin, C.ink, 0.02);
    if (p.dir === 1) { circle(0.44, 0.45, 0.022, C.ink); circle(0.56, 0.45, 0.022, C.ink); }
    if (p.dir >= 2) { circle(0.5 + fx * 0.07, 0.44, 0.022, C.ink); poly([[0.5 + fx * 0.14, 0.42], [0.5 + fx * 0.22, 0.49], [0.5 + fx * 0.13, 0.51]], C.skin, C.ink, 0.015); }
    rect(0.35, 0.25, 0.65, 0.33, C.hat, C.hatShade, 0.015, 0.02);
    [0.39, 0.61, 0.5].forEach((x) => circle(x, 0.2, 0.1, C.hat, C.hatShade, 0.015));
    // the facing mark: a triangle on the side the chef faces (it interacts with that cell)
    const tip = [0.5 + fx * 0.5, 0.5 + fy * 0.5], side = [-fy * 0.13, fx * 0.13], base = [0.5 + fx * 0.37, 0.5 + fy * 0.37];
    poly([tip, [base[0] + side[0], base[1] + side[1]], [base[0] - side[0], base[1] - side[1]]], dark, C.ink, 0.015);
    if (p.held) item(p.held, 0.5 + fx * 0.28, 0.68 + fy * 0.12, 0.5);
    rect(0.02, 0.02, isYou ? 0.38 : 0.3, 0.2, isYou ? color : dark, "#fff", 0.02, 0.05);
    text(isYou ? "YOU" : "AI", isYou ? 0.2 : 0.16, 0.115, 0.13, "#fff");
  }

  function planPath(p, plan, grid) {   // where the agent's queued actions lead (ignoring the other chef)
    let [x, y] = p.pos, dir = p.dir;
    const pts = [], stars = [];
    for (const a of plan) {
      if (a < 4) {
        dir = a;
        const nx = x + DIRS[a][0], ny = y + DIRS[a][1];
        if (grid[ny] && grid[ny][nx] === " ") { x = nx; y = ny; }
        pts.push([x, y]);
      } else if (a === INTERACT) stars.push([x + DIRS[dir][0], y + DIRS[dir][1]]);
    }
    return { pts, stars };
  }
  function drawPlan(p, plan, grid) {
    if (!plan || !plan.length) return;
    const { pts, stars } = planPath(p, plan, grid);
    ctx.save();
    ctx.strokeStyle = "rgba(36,168,64,0.85)"; ctx.lineWidth = 0.06 * T; ctx.setLineDash([0.12 * T, 0.1 * T]);
    ctx.beginPath(); ctx.moveTo((p.pos[0] + 0.5) * T, (p.pos[1] + 0.5) * T);
    pts.forEach(([x, y]) => ctx.lineTo((x + 0.5) * T, (y + 0.5) * T));
    ctx.stroke(); ctx.restore();
    pts.forEach(([x, y], i) => tile(x, y, () => circle(0.5, 0.5, 0.07, `rgba(36,168,64,${1 - i / (pts.length + 2)})`, "#fff", 0.015)));
    stars.forEach(([x, y]) => tile(x, y, () => circle(0.5, 0.5, 0.2, null, "rgba(36,168,64,0.9)", 0.06)));
  }

  // ---------------------------------------------------------------- the whole picture
  function servingDir(grid, x, y) {
    for (let d = 0; d < 4; d++) {
      const nx = x + DIRS[d][0], ny = y + DIRS[d][1];
      if (grid[ny] && grid[ny][nx] === " ") return [1, 0, 3, 2][d];   // point away from the floor
    }
    return 2;
  }
  function draw() {
    const h = live.hello, f = live.frame;
    if (!h) return;
    const { grid, width, height, cook_time: cookTime } = h.layout;
    const dpr = window.devicePixelRatio || 1;
    if (canvas.width !== width * T * dpr) {
      canvas.width = width * T * dpr; canvas.height = height * T * dpr;
      canvas.style.aspectRatio = `${width} / ${height}`;
    }
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    const objs = {};
    (f ? f.objects : []).forEach((o) => { objs[o.pos.join(",")] = o; });
    for (let y = 0; y < height; y++) for (let x = 0; x < width; x++) {
      const c = grid[y][x], here = objs[`${x},${y}`];
      tile(x, y, () => {
        if (c === " ") { rect(0, 0, 1, 1, C.grout); rect(0.03, 0.03, 1, 1, C.floor[(x + y) % 2]); }
        else if (c === "X") counter();
        else if (c === "P") pot(here, cookTime);
        else if (c === "O") crate("onion");
        else if (c === "T") crate("tomato");
        else if (c === "D") dishes();
        else if (c === "S") serving(servingDir(grid, x, y));
        if (here && c !== "P") item(here, 0.5, 0.47, 0.8);
      });
    }
    if (!f) return;
    drawPlan(f.players[h.agent_index], f.plan, grid);
    f.players.forEach((p, i) => tile(p.pos[0], p.pos[1], () => chef(p, i, i === h.human_index)));
  }

  function showHud() {
    const f = live.frame, h = live.hello;
    if (!f || !h) return;
    $("score").textContent = f.score;
    $("soups").textContent = f.soups;
    const secs = Math.ceil(f.time_left / h.fps);
    $("time").textContent = `${Math.floor(secs / 60)}:${String(secs % 60).padStart(2, "0")}`;
    $("time").dataset.steps = f.time_left;
    $("plan").textContent = f.plan && f.plan.length ? f.plan.map((a) => ARROWS[a]).join(" ") : "–";
    $("status").textContent = `step ${f.t} / ${h.horizon} · ${h.fps} steps/s · game ${h.game}`;
  }

  function showSummary(s) {
    const a = s.agent || {}, ms = (v) => (v === undefined ? "–" : `${Number(v).toFixed(1)} ms`);
    const how = a.kind === "runtime" ? "planner behind the action queue" : "policy called in the tick";
    const rows = [["Score", s.score], ["Soups delivered", s.soups], ["Steps", `${s.steps} / ${s.horizon}`],
      ["Agent", how],
      ["Agent queue underruns", a.underruns ?? "–"], ["Plans made", a.plans ?? "–"],
      ["Planning latency (median)", ms(a.latency_median_ms)], ["Planning latency (p95)", ms(a.latency_p95_ms)],
      ["Ticks that waited on the agent", s.slow_ticks], ["Agent errors (fell back to STAY)", a.errors ?? 0]];
    if (s.recorded) rows.push(["Saved as", s.recorded]);
    const el = $("summary");
    el.innerHTML = "<table>" + rows.map(([k, v]) => `<tr><td>${k}</td><td></td></tr>`).join("") + "</table>";
    el.querySelectorAll("td:last-child").forEach((td, i) => { td.textContent = String(rows[i][1]); });
    el.hidden = false;
  }

  // ---------------------------------------------------------------- connection and keys
  function send(msg) {
    if (ws && ws.readyState === WebSocket.OPEN) { ws.send(JSON.stringify(msg)); live.sent++; }
  }
  function onMessage(ev) {
    let m;
    try { m = JSON.parse(ev.data); } catch { return; }
    if (m.type === "hello") {
      live.hello = m; live.frame = m.state;
      $("partner").textContent = m.partner; $("partner2").textContent = m.partner;
      setStatus("ready", "Press space (or click Start) to play");
    } else if (m.type === "state") {
      live.frame = m; live.frames++;
      if (live.status !== "playing") setStatus("playing");
    } else if (m.type === "end") {
      live.summary = m.summary;
      showSummary(m.summary);
      setStatus("ended", m.summary.ended === "finished" ? "Time's up!" : `Game ended (${m.summary.ended})`);
    } else if (m.type === "error") {
      live.errors.push(m.message);
      if (m.fatal) setStatus("error", m.message);
    }
    showHud();
    draw();
  }
  function connect() {
    const proto = location.protocol === "https:" ? "wss" : "ws";
    ws = new WebSocket(`${proto}://${location.host}/ws`);
    ws.onmessage = onMessage;
    ws.onclose = () => { if (live.status !== "ended" && live.status !== "error") setStatus("closed", "Connection closed"); };
  }
  function start() { if (live.status === "ready") { send({ type: "start" }); setStatus("starting", "Go!"); } }

  window.addEventListener("keydown", (e) => {
    if (!(e.key in KEYS) && e.key !== "Enter") return;
    e.preventDefault();
    if (live.status === "ready" && (e.key === " " || e.key === "Enter")) start();
    else if ((live.status === "playing" || live.status === "starting") && e.key in KEYS) {
      send({ type: "action", action: KEYS[e.key] });
    }
    else if (live.status === "ended" && e.key === "Enter") location.reload();
  });
  $("start").addEventListener("click", start);
  $("again").addEventListener("click", () => location.reload());
  window.addEventListener("resize", draw);
  connect();
})();
