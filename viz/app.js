// qpik dashboard: telemetry in (WebSocket, >= 20 Hz), commands out. No build step.
"use strict";

(function () {
  const cfg = window.QPIK;
  const N = 250;  // points kept per plot: 10 s at 25 Hz
  const $ = (id) => document.getElementById(id);
  const state = { received: 0, last: null, errors: [], acks: 0, ws: null, viewer: null };
  window.qpikDashboard = state;

  $("title").textContent = cfg.description || cfg.robot;
  // qpik's MeshCat server, on the host this page came from (127.0.0.1 unless --host).
  const mcHost = `${location.hostname}:${cfg.meshcat_port}`;
  $("meshcat-link").href = `http://${mcHost}/static/`;

  // --- the 3-D view: MeshCat's own viewer, fed by qpik's MeshCat server -------------
  const mc = document.createElement("script");
  mc.src = `http://${mcHost}/static/main.min.js`;
  mc.onload = () => {
    state.viewer = new MeshCat.Viewer($("meshcat-pane"));
    window.viewer = state.viewer;
    paceRenders(state.viewer);
    // MeshCat's viewer does not reconnect by itself: when its server is restarted (qpik
    // restarts a dead one on the same port), connect again.
    const connectViewer = () => {
      state.viewer.connect(`ws://${mcHost}/`);
      state.viewer.connection.onclose = () => setTimeout(connectViewer, 1000);
    };
    connectViewer();
    // The server replays the scene in order and qpik sends its ready node last: until it
    // is here, say that the scene is loading (a Panda's meshes take seconds).
    const ready = () => {
      const m = state.viewer.scene_tree.children.meshcat;
      const q = m && m.children.qpik;
      if (q && q.children.ready && Object.keys(q.children.ready.children).length) {
        $("view-status").textContent = "";
      } else {
        setTimeout(ready, 250);
      }
    };
    ready();
  };
  document.head.appendChild(mc);

  // --- the 3-D view's share of the page ---------------------------------------------
  // MeshCat draws at every animation frame in which its scene changed. On a GPU a frame
  // costs a few ms; in software WebGL (a machine without a GPU, a remote desktop) one
  // frame of a Panda blocks the page's thread for 0.3-0.7 s, and drawing at every frame
  // leaves the controls, the plots and the telemetry nothing: a slider's input took 14 s
  // to be sent on a loaded machine. A frame's cost is the time from its render to the
  // next frame (the compositing it makes that frame wait for); one that cost more than
  // SLOW_FRAME_MS is followed by as much time without drawing, so the view takes at most
  // half of the page's time. The scene stays marked for drawing, so its latest state is
  // drawn then. Faster frames are never held back. A cost is capped at MAX_HOLD_MS and
  // a page that was hidden (no frames run) starts afresh: neither is the view's cost.
  const SLOW_FRAME_MS = 50, MAX_HOLD_MS = 1000;
  state.view = { renders: 0, cost_ms: 0, max_ms: 0, busy_ms: 0, paced: 0 };
  function paceRenders(viewer) {
    const render = viewer.render.bind(viewer);
    let next = 0, pending = null;  // the last render's start, until its cost is settled
    const settle = (which) => {
      // (the frame callback settles only its own render: MeshCat's callback may have
      // settled it and drawn the next one in the same frame)
      if (pending === null || (which !== undefined && which !== state.view.renders)) return;
      const now = performance.now();
      const cost = Math.min(now - pending, MAX_HOLD_MS);
      pending = null;
      Object.assign(state.view, { cost_ms: cost, max_ms: Math.max(state.view.max_ms, cost),
                                  busy_ms: state.view.busy_ms + cost });
      next = cost > SLOW_FRAME_MS ? now + cost : 0;
    };
    document.addEventListener("visibilitychange", () => { pending = null; next = 0; });
    viewer.render = () => {
      settle();  // MeshCat's callback comes first in the frame after a render
      const t0 = performance.now();
      if (t0 < next) { state.view.paced += 1; return; }  // needs_render stays set
      render();
      state.view.renders += 1;
      pending = t0;
      const which = state.view.renders;
      requestAnimationFrame(() => settle(which));  // (where the scene did not change since)
    };
    // a capture (MeshCat's capture_image) draws now, paced or not
    viewer.capture_image = () => { render(); return viewer.renderer.domElement.toDataURL(); };
  }

  // --- plots ---------------------------------------------------------------------------
  const colors = ["#2563eb", "#dc2626", "#16a34a", "#9333ea", "#ea580c", "#0891b2", "#ca8a04",
                  "#db2777", "#4b5563", "#65a30d"];
  const width = () => Math.max(280, $("side").clientWidth - 36);
  const t = [];
  const qdot = cfg.joint_names.map(() => []);
  const err = cfg.levels.map(() => []);
  const manip = [], sigma = [];
  const limitSeries = [];
  state.t = t;
  state.plot_points = N;
  const qdotSeries = [{}];
  cfg.joint_names.forEach((name, j) => {
    qdotSeries.push({ label: name, stroke: colors[j % colors.length], width: 1.2 });
  });
  cfg.joint_names.forEach((name, j) => {
    const c = colors[j % colors.length];
    qdotSeries.push({ label: `+limit ${j + 1}`, stroke: c, dash: [4, 4], width: 0.8 });
    qdotSeries.push({ label: `-limit ${j + 1}`, stroke: c, dash: [4, 4], width: 0.8 });
    limitSeries.push([], []);
  });
  const opts = (series, extra) => Object.assign({
    width: width(), height: 118, series: series, legend: { show: false },
    scales: { x: { time: false } }, axes: [{ size: 28 }, { size: 48 }],
  }, extra || {});
  const plotQdot = new uPlot(opts(qdotSeries), [t, ...qdot, ...limitSeries], $("plot-qdot"));
  const errSeries = [{}, ...cfg.levels.map((name, k) => (
    { label: `level ${k}: ${name}`, stroke: colors[k], width: 1.5 }))];
  const expo = (u, vals) => vals.map((v) => (v === null ? "" : Number(v).toExponential(0)));
  const plotErr = new uPlot(opts(errSeries, {
    scales: { x: { time: false }, y: { distr: 3, log: 10 } },
    axes: [{ size: 28 }, { size: 48, values: expo }],
    legend: { show: true, live: false } }), [t, ...err], $("plot-err"));
  const plotManip = new uPlot(opts([{}, { label: "manipulability √det(JJᵀ)", stroke: colors[2] },
    { label: "σ_min(J)", stroke: colors[0] }], { legend: { show: true, live: false } }),
    [t, manip, sigma], $("plot-manip"));
  // collision avoidance: the closest pair's distance and the security distance d_s
  const dist = [], dS = [];
  const collide = cfg.collisions && cfg.collisions.length > 0;
  const dsMin = collide ? Math.min(...cfg.collisions.map((c) => c.d_s)) : 0;
  const plotDist = collide ? new uPlot(opts([{}, { label: "closest pair", stroke: colors[1] },
    { label: "d_s", stroke: "#6b7280", dash: [4, 4] }], { legend: { show: true, live: false } }),
  [t, dist, dS], $("plot-distance")) : null;
  if (!collide) $("panel-distance").hidden = true;
  // on the MuJoCo plant (qpik sim --viz): its tracking error and its largest torque
  const plantErr = [], plantTau = [];
  const plantPlot = cfg.plant ? new uPlot(opts([{},
    { label: "tracking error [mm]", stroke: colors[1], scale: "mm" },
    { label: "largest |τ| [% of limit]", stroke: colors[0], scale: "pct" }], {
    scales: { x: { time: false }, mm: {}, pct: { range: [0, 100] } },
    axes: [{ size: 28 }, { scale: "mm", size: 48 }, { scale: "pct", side: 1, size: 36 }],
    legend: { show: true, live: false } }), [t, plantErr, plantTau], $("plot-plant")) : null;
  // a closed mechanism: the norm of its closures' stacked residual (the loop stays shut)
  const closure = [];
  const closed = cfg.closures && cfg.closures.length > 0;
  const closurePlot = closed ? new uPlot(opts([{}, { label: "closure residual", stroke: colors[5] }], {
    scales: { x: { time: false }, y: { distr: 3, log: 10 } },
    axes: [{ size: 28 }, { size: 48, values: expo }] }), [t, closure], $("plot-closure")) : null;
  if (closed) $("closure-names").textContent = `${cfg.closures.join(", ")}; motors ${cfg.motors.join(", ")}`;
  else $("panel-closure").hidden = true;
  // what the plots hold, for a page's reader (the browser tests read it in one call)
  state.series = { t, qdot, err, manip, sigma, dist, dS, plantErr, plantTau, closure };
  if (cfg.plant) $("plant-mode").textContent = cfg.plant;
  else $("panel-plant").hidden = true;

  // --- joint bars ------------------------------------------------------------------------
  const bars = cfg.bar_names.map((name) => {
    const row = document.createElement("div");
    row.className = "bar";
    row.innerHTML = `<span title="${name}">${name}</span><div class="track"><div class="dot"></div></div>`;
    $("bars").appendChild(row);
    return row;
  });

  // --- controls --------------------------------------------------------------------------
  const send = (obj) => {
    if (state.ws && state.ws.readyState === WebSocket.OPEN) state.ws.send(JSON.stringify(obj));
  };
  state.send = send;
  $("pause").onclick = () => send({ cmd: "pause" });
  $("resume").onclick = () => send({ cmd: "resume" });
  $("reset").onclick = () => send({ cmd: "reset" });
  // Only the controls that act on this scenario; each shows the controller's real value
  // (a sine or a circle moves it) except while the user holds it.
  const touched = new Map();  // element -> time of the user's last input
  const userHolds = (el) => document.activeElement === el && performance.now() - (touched.get(el) || -1e9) < 1500;
  const showValue = (el, v, digits) => {
    if (v === null || v === undefined || userHolds(el)) return;
    el.value = v;
    el.nextElementSibling.textContent = Number(v).toFixed(digits);
  };
  const sec = $("secondary");
  const secDigits = cfg.secondary === "swivel" ? 1 : 3;
  const notes = [];
  if (cfg.secondary) {
    const [slo, shi] = cfg.secondary_limits;
    Object.assign(sec, { min: slo, max: shi, step: (shi - slo) / 360, value: 0 });
    $("secondary-label").textContent = cfg.secondary === "swivel" ? "swivel [deg]" : "elbow y [m]";
    sec.oninput = () => {
      touched.set(sec, performance.now());
      $("secondary-value").textContent = Number(sec.value).toFixed(secDigits);
      send({ cmd: "set_secondary", value: Number(sec.value) });
    };
  } else {
    $("secondary-row").hidden = true;
    notes.push("no secondary task (swivel or elbow) in this scenario");
  }
  // x, y, z sliders (ids prefix-x...) that send cmd with the axis; hidden for the
  // axes not in `axes`
  const axisSliders = (prefix, axes, limit, step, cmd) => ["x", "y", "z"].forEach((axis) => {
    const el = $(`${prefix}-${axis}`);
    if (!axes.includes(axis)) {
      $(`row-${prefix}-${axis}`).hidden = true;
      return;
    }
    Object.assign(el, { min: -limit, max: limit, step: step, value: 0 });
    el.oninput = () => {
      touched.set(el, performance.now());
      el.nextElementSibling.textContent = Number(el.value).toFixed(3);
      send({ cmd: cmd, axis: axis, value: Number(el.value) });
    };
  });
  axisSliders("off", cfg.offset_axes, cfg.offset_limit, 0.001, "set_offset");
  if (!cfg.offset_axes) notes.push("no hand task to offset");
  document.querySelectorAll(".obs-name").forEach((el) => { el.textContent = cfg.obstacle || ""; });
  axisSliders("obs", cfg.obstacle ? "xyz" : "", cfg.obstacle_limit, 0.005, "move_obstacle");
  $("controls-note").textContent = notes.join("; ");
  for (const [id, values] of [["solver", cfg.solvers], ["method", cfg.methods]]) {
    const sel = $(id);
    values.forEach((v) => sel.add(new Option(v, v)));
    sel.onchange = () => send({ cmd: `set_${id}`, value: sel.value });
  }

  // --- telemetry ----------------------------------------------------------------------------
  const fmt = (x, d) => (x === null || x === undefined ? "–" : Number(x).toFixed(d));
  const sci = (x) => (x === null || x === undefined ? "–" : Number(x).toExponential(1));
  const push = (arr, v) => { arr.push(v); if (arr.length > N) arr.shift(); };

  // The plots are redrawn at most PLOT_HZ times a second, in an animation frame: the
  // telemetry comes at 25 Hz and every redraw repaints each plot's canvas, which cost the
  // page as much as its 3-D view where the browser draws in software. Every message's
  // values are kept; a hidden page (no animation frames) redraws once when shown.
  const PLOT_HZ = 10;
  let plotTimer = null, plotsDrawn = 0;
  state.plots = { redraws: 0 };
  function drawPlots() {
    plotTimer = null;
    plotsDrawn = performance.now();
    state.plots.redraws += 1;
    plotQdot.setData([t, ...qdot, ...limitSeries]);
    plotErr.setData([t, ...err]);
    plotManip.setData([t, manip, sigma]);
    if (plotDist) plotDist.setData([t, dist, dS]);
    if (plantPlot) plantPlot.setData([t, plantErr, plantTau]);
    if (closurePlot) closurePlot.setData([t, closure]);
  }
  function schedulePlots() {
    if (plotTimer !== null) return;
    const wait = Math.max(0, plotsDrawn + 1000 / PLOT_HZ - performance.now());
    plotTimer = setTimeout(() => requestAnimationFrame(drawPlots), wait);
  }

  let epoch = null;
  function onTelemetry(m) {
    state.received += 1;
    state.last = m;
    if (m.epoch !== epoch || (t.length && m.t < t[t.length - 1])) {
      // a reset (or a page that joins a run): start the plots afresh, one time axis
      epoch = m.epoch;
      for (const a of [t, ...qdot, ...err, manip, sigma, dist, dS, plantErr, plantTau,
        closure, ...limitSeries]) a.length = 0;
    }
    if (m.viewer === "restarting") $("view-status").textContent = "the 3-D view's server died: restarting it…";
    else if (m.viewer === "lost") $("view-status").textContent = "the 3-D view is lost (its server died repeatedly); the controller runs on";
    else if ($("view-status").textContent.startsWith("the 3-D view")) $("view-status").textContent = "";
    if (cfg.secondary) showValue(sec, m.secondary_value, secDigits);
    ["x", "y", "z"].forEach((axis, i) => {
      if (cfg.offset_axes.includes(axis)) showValue($(`off-${axis}`), m.offset[i], 3);
    });
    push(t, m.t);
    m.qdot.forEach((v, j) => push(qdot[j], v));
    cfg.v_max.forEach((v, j) => {  // null: an unbounded coordinate (a free base)
      push(limitSeries[2 * j], v); push(limitSeries[2 * j + 1], v === null ? null : -v);
    });
    cfg.levels.forEach((_, k) => push(err[k], Math.max(m.residuals[k] ?? 1e-16, 1e-16)));
    push(manip, m.manipulability);
    push(sigma, m.sigma_min);
    if (collide) {
      push(dist, m.min_distance);
      push(dS, dsMin);
      $("closest-pair").textContent = m.min_distance_pair.length ? `${m.min_distance_pair.join(" – ")}: ${fmt(m.min_distance, 3)} m` : "";
    }
    if (plantPlot && m.plant) {
      push(plantErr, 1e3 * m.plant.tracking_error_m);
      push(plantTau, m.plant.torque_share === null ? null : 100 * m.plant.torque_share);
      $("plant-counts").textContent = `max ${fmt(1e3 * m.plant.tracking_error_max_m, 3)} mm, saturated ${m.plant.saturated_steps}, limit violations ${m.plant.limit_violations}`;
    }
    if (closurePlot) {
      push(closure, Math.max(m.closure_residual ?? 1e-16, 1e-16));
    }
    if (cfg.obstacle) {
      // (the sliders' own offset: the obstacle glides there, m.obstacle_offset)
      ["x", "y", "z"].forEach((axis, i) => showValue($(`obs-${axis}`), m.obstacle_goal[i], 3));
    }
    schedulePlots();
    $("step").textContent = m.step + (m.paused ? " (paused)" : "");
    $("time").textContent = `${fmt(m.t, 2)} s`;
    $("status").textContent = m.status;
    $("alpha").textContent = fmt(m.alpha, 3);
    $("solve-us").textContent = `${fmt(m.solve_us, 1)} µs`;
    $("drift").textContent = m.hand_drift_m === null ? "–" : `${sci(m.hand_drift_m)} m`;
    $("elbow").textContent = m.elbow ? m.elbow.map((v) => v.toFixed(3)).join(", ") : "–";
    $("swivel").textContent = m.swivel_deg === null ? "–" : `${fmt(m.swivel_deg, 1)}°`;
    if ($("solver").value !== m.solver && document.activeElement !== $("solver")) $("solver").value = m.solver;
    if ($("method").value !== m.method && document.activeElement !== $("method")) $("method").value = m.method;
    m.q_bars.forEach((q, j) => {
      const lo = cfg.q_min[j], hi = cfg.q_max[j];
      const frac = Math.min(1, Math.max(0, (q - lo) / (hi - lo)));
      bars[j].querySelector(".dot").style.left = `${100 * frac}%`;
      bars[j].classList.toggle("warn", Math.min(q - lo, hi - q) < cfg.warn_margin);
    });
  }

  function show(kind, text) {
    const el = $("message");
    el.className = `message ${kind}`;
    el.textContent = text;
  }

  function connect() {
    const ws = new WebSocket(`ws://${location.host}/ws`);
    state.ws = ws;
    ws.onopen = () => { $("connection").textContent = "live"; $("connection").className = "badge ok"; };
    ws.onclose = () => {
      $("connection").textContent = "reconnecting…";
      $("connection").className = "badge bad";
      setTimeout(connect, 1000);
    };
    ws.onmessage = (ev) => {
      const m = JSON.parse(ev.data);
      if (m.type === "telemetry") onTelemetry(m);
      else if (m.type === "error") { state.errors.push(m.message); show("error", m.message); }
      else if (m.type === "ack") { state.acks += 1; show("ack", m.message); }
    };
  }
  connect();
  window.addEventListener("resize", () => {
    for (const p of [plotQdot, plotErr, plotManip, plotDist, plantPlot, closurePlot]) {
      if (p) p.setSize({ width: width(), height: 118 });
    }
  });
})();
