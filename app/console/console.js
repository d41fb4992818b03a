/* dttgf console: a small client of the public REST API (/v1/...), no framework, no build.
 *
 * Pieces, top to bottom: helpers and the API client; the map (projection, canvas drawing,
 * zoom/pan, hover index); the panels (sites, plan form, job, result, recent jobs); start-up.
 *
 * Projection (decision, see docs/console.md): geographic sites are drawn in Web Mercator
 * scaled to the view. It is conformal, so at the scale of a patrol area (a few km to a
 * few hundred km) shapes and relative distances look right in every direction, and it is
 * the projection of {z}/{x}/{y} tiles, so an optional base map lines up without
 * re-projection. Its scale grows with latitude (1/cos φ); the scale bar is computed at the
 * view's centre latitude. Planar x/y sites are drawn as given, y up, with equal axes.
 *
 * Speed: everything is drawn on one <canvas> (no DOM node per site), batched into one path
 * per colour; hover uses a uniform grid over the sites (built once per site set), so a
 * mousemove looks at a handful of cells, not all 20,000 sites. Hover highlights go on a
 * second, transparent canvas so that they never redraw the map.
 */
(() => {
  "use strict";

  // ------------------------------------------------------------------ helpers
  const $ = (sel, root = document) => root.querySelector(sel);
  const TERMINAL = new Set(["succeeded", "failed", "cancelled"]);
  const MAP_BG = "#f3f5f7"; // --map-bg in console.css; tests count pixels that differ from it
  const GEO_ONLY = new Set(["geojson", "qgc-plan", "wpl"]);
  const POLL_MS = 500; // job view while a job runs
  const LIST_MS = 5000; // recent jobs and /readyz

  function el(tag, attrs = {}, ...children) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs)) {
      if (v === undefined || v === null || v === false) continue;
      if (k === "class") e.className = v;
      else if (k === "text") e.textContent = v;
      else if (k.startsWith("data-")) e.setAttribute(k, v);
      else e[k] = v;
    }
    for (const c of children) e.append(c);
    return e;
  }

  const nf = new Intl.NumberFormat("en-US");
  const count = (n) => nf.format(n);

  function fmtLength(m) {
    if (m === null || m === undefined || !Number.isFinite(m)) return "—";
    if (Math.abs(m) < 1000) return `${m.toFixed(0)} m`;
    return `${(m / 1000).toFixed(Math.abs(m) < 100000 ? 2 : 1)} km`;
  }

  function fmtDuration(s) {
    if (s === null || s === undefined || !Number.isFinite(s)) return "—";
    const t = Math.round(s);
    const h = Math.floor(t / 3600), mi = Math.floor((t % 3600) / 60), se = t % 60;
    const pad = (x) => String(x).padStart(2, "0");
    return h > 0 ? `${h}:${pad(mi)}:${pad(se)}` : `${mi}:${pad(se)}`;
  }

  function fmtAgo(t) {
    if (!t) return "";
    const d = Date.now() / 1000 - t;
    if (d < 60) return "just now";
    if (d < 3600) return `${Math.floor(d / 60)} min ago`;
    if (d < 86400) return `${Math.floor(d / 3600)} h ago`;
    return new Date(t * 1000).toLocaleDateString();
  }

  /** Route colours: ten well-separated ones, then golden-angle hues. */
  const PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf",
    "#8c564b", "#e377c2", "#7f7f00", "#393b79"];
  function routeColour(k) {
    if (k < PALETTE.length) return PALETTE[k];
    const hue = (k * 137.508) % 360;
    return `hsl(${hue.toFixed(1)}, 62%, ${k % 2 ? 38 : 48}%)`;
  }

  // ------------------------------------------------------------------ API client
  /** An RFC 9457 problem from the API (or a network failure, status 0). */
  class ApiError extends Error {
    constructor(status, body) {
      const detail = (body && (body.detail || body.title)) || `HTTP ${status}`;
      super(detail);
      this.status = status;
      this.detail = detail;
      this.field = body && body.field;
      this.errors = (body && body.errors) || [];
    }
  }

  // The API key (once the service has keys, every /v1 request needs one): kept in this
  // tab's sessionStorage, or with "remember" in localStorage, never in the page's URL.
  const KEY_ITEM = "dttgf.apiKey";
  function apiKey() {
    return sessionStorage.getItem(KEY_ITEM) || localStorage.getItem(KEY_ITEM) || "";
  }
  function setApiKey(key, remember) {
    sessionStorage.removeItem(KEY_ITEM);
    localStorage.removeItem(KEY_ITEM);
    if (key) (remember ? localStorage : sessionStorage).setItem(KEY_ITEM, key);
  }
  function authHeaders() {
    const key = apiKey();
    return key ? { Authorization: `Bearer ${key}` } : {};
  }
  /** Open the key form, saying why (a 401's detail). */
  function askForKey(why) {
    const form = $("#key-form");
    if (!form) return;
    $("#key-note").textContent = why || "";
    // Once: the job list's polling answers 401 again every few seconds.
    if (!form.hidden) return;
    form.hidden = false;
    $("#api-key").focus();
  }

  async function request(method, path, body, contentType) {
    const init = { method, headers: { Accept: "application/json, application/problem+json", ...authHeaders() } };
    if (body !== undefined) {
      init.body = body;
      init.headers["Content-Type"] = contentType || "application/json";
    }
    let resp;
    try {
      resp = await fetch(path, init);
    } catch (exc) {
      throw new ApiError(0, { detail: `the service did not answer (${exc.message})` });
    }
    const type = resp.headers.get("Content-Type") || "";
    const data = type.includes("json") ? await resp.json().catch(() => null) : null;
    if (resp.status === 401) askForKey((data && data.detail) || "this service needs an API key");
    if (!resp.ok) throw new ApiError(resp.status, data || { detail: `HTTP ${resp.status} ${resp.statusText}` });
    return data;
  }
  const api = {
    get: (path) => request("GET", path),
    post: (path, body, type) => request("POST", path, body, type),
    postJson: (path, obj) => request("POST", path, JSON.stringify(obj), "application/json"),
    del: (path) => request("DELETE", path),
  };

  /** Show a problem in a .problem box: its detail and the field it names. */
  function showProblem(box, err, prefix = "") {
    if (!err) {
      box.hidden = true;
      box.textContent = "";
      return;
    }
    box.textContent = "";
    if (prefix) box.append(prefix);
    const detail = err.detail || String(err.message || err);
    // The API's details usually start with the field they name; say it once.
    if (err.field && !detail.startsWith(err.field)) box.append(el("code", { text: err.field }), ": ");
    box.append(detail);
    const more = (err.errors || []).filter((e) => e.field && e.field !== err.field).slice(0, 5);
    for (const e of more) box.append("\n", el("code", { text: e.field }), `: ${e.message || e.detail || ""}`);
    box.hidden = false;
  }

  // ------------------------------------------------------------------ projection
  const R_EARTH = 6378137; // WGS84 semi-major axis: Web Mercator's sphere
  const MAX_LAT = 85.05112878;
  const WORLD = 256; // world units: the tile pyramid's zoom-0 pixels

  /** Web Mercator to world units (x right, y down, both in [0, 256)), as tiles use. */
  function mercator(lat, lon) {
    const phi = (Math.max(-MAX_LAT, Math.min(MAX_LAT, lat)) * Math.PI) / 180;
    return [((lon + 180) / 360) * WORLD,
      (0.5 - Math.log(Math.tan(Math.PI / 4 + phi / 2)) / (2 * Math.PI)) * WORLD];
  }
  function inverseLat(wy) {
    const n = Math.PI - (2 * Math.PI * wy) / WORLD;
    return (180 / Math.PI) * Math.atan(Math.sinh(n));
  }

  /**
   * A drawable set of sites: world coordinates, ids, home, and what is drawn over them
   * (routes of a result, or the best tour so far). `coords` are [lat, lon] or [x, y].
   */
  function makeModel(kind, coords, ids, home) {
    const n = coords.length;
    const wx = new Float64Array(n), wy = new Float64Array(n);
    for (let i = 0; i < n; i++) {
      const c = coords[i];
      if (!c) { wx[i] = NaN; wy[i] = NaN; continue; }
      if (kind === "geo") {
        const p = mercator(c[0], c[1]);
        wx[i] = p[0];
        wy[i] = p[1];
      } else {
        wx[i] = c[0];
        wy[i] = -c[1]; // screen y grows down; planar y is up
      }
    }
    const m = { kind, n, wx, wy, ids, home: home ?? 0, routes: [], tour: null, tourVersion: null,
      selected: -1, siteRoute: null, sitePos: null, tourPos: null, depot: null, grid: null };
    m.grid = buildGrid(wx, wy);
    return m;
  }

  /** Attach routes: [{idx (site indices in flying order), closed, waypoints: [a, b)}]. */
  function setRoutes(m, routes) {
    m.routes = routes;
    m.tour = null;
    m.siteRoute = new Int32Array(m.n).fill(-1);
    m.sitePos = new Int32Array(m.n).fill(-1);
    m.depot = new Uint8Array(m.n);
    routes.forEach((r, k) => {
      r.colour = r.colour || routeColour(k);
      const [a, b] = r.waypoints;
      for (let j = 0; j < r.idx.length; j++) {
        const i = r.idx[j];
        if (j >= a && j < b) {
          if (m.siteRoute[i] < 0) { m.siteRoute[i] = k; m.sitePos[i] = j - a; }
        } else m.depot[i] = 1;
      }
    });
  }

  function setTour(m, tour, version) {
    m.tour = tour;
    m.tourVersion = version;
    m.tourPos = new Int32Array(m.n).fill(-1);
    for (let j = 0; j < tour.length; j++) m.tourPos[tour[j]] = j;
  }

  /**
   * A uniform grid over the sites for hover: cells hold about two sites each (at most
   * 1024 per side), stored as a counting sort (cell start offsets + site indices).
   */
  function buildGrid(wx, wy) {
    const n = wx.length;
    let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
    for (let i = 0; i < n; i++) {
      const x = wx[i], y = wy[i];
      if (!(x === x)) continue; // NaN: a site no result placed
      if (x < x0) x0 = x;
      if (x > x1) x1 = x;
      if (y < y0) y0 = y;
      if (y > y1) y1 = y;
    }
    if (!(x0 <= x1)) return null;
    const w = Math.max(x1 - x0, 1e-12), h = Math.max(y1 - y0, 1e-12);
    const cell = Math.max(Math.sqrt((w * h * 2) / Math.max(n, 1)), Math.max(w, h) / 1024, 1e-12);
    const gx = Math.min(1024, Math.floor(w / cell) + 1), gy = Math.min(1024, Math.floor(h / cell) + 1);
    const start = new Int32Array(gx * gy + 1);
    const cellOf = new Int32Array(n).fill(-1);
    for (let i = 0; i < n; i++) {
      if (!(wx[i] === wx[i])) continue;
      const cx = Math.min(gx - 1, Math.floor((wx[i] - x0) / cell));
      const cy = Math.min(gy - 1, Math.floor((wy[i] - y0) / cell));
      cellOf[i] = cy * gx + cx;
      start[cellOf[i] + 1]++;
    }
    for (let c = 0; c < gx * gy; c++) start[c + 1] += start[c];
    const fill = start.slice(0, gx * gy);
    const items = new Int32Array(start[gx * gy]);
    for (let i = 0; i < n; i++) if (cellOf[i] >= 0) items[fill[cellOf[i]]++] = i;
    return { x0, y0, x1, y1, cell, gx, gy, start, items };
  }

  /** The site nearest to world (x, y) within world radius r, or -1. */
  function nearest(m, x, y, r) {
    const g = m.grid;
    if (!g) return -1;
    let best = -1, bd = r * r;
    const i0 = Math.max(0, Math.floor((x - r - g.x0) / g.cell)), i1 = Math.min(g.gx - 1, Math.floor((x + r - g.x0) / g.cell));
    const j0 = Math.max(0, Math.floor((y - r - g.y0) / g.cell)), j1 = Math.min(g.gy - 1, Math.floor((y + r - g.y0) / g.cell));
    if (i0 > i1 || j0 > j1) return -1;
    if ((i1 - i0 + 1) * (j1 - j0 + 1) > 4 * m.n) {
      // Zoomed far out: the radius covers more cells than there are sites; scan them.
      for (let i = 0; i < m.n; i++) {
        const d = (m.wx[i] - x) ** 2 + (m.wy[i] - y) ** 2;
        if (d <= bd) { bd = d; best = i; }
      }
      return best;
    }
    for (let j = j0; j <= j1; j++) {
      for (let i = i0; i <= i1; i++) {
        const c = j * g.gx + i;
        for (let k = g.start[c]; k < g.start[c + 1]; k++) {
          const s = g.items[k];
          const d = (m.wx[s] - x) ** 2 + (m.wy[s] - y) ** 2;
          if (d <= bd) { bd = d; best = s; }
        }
      }
    }
    return best;
  }

  // ------------------------------------------------------------------ the map
  class MapView {
    constructor(wrap, canvas, overlay) {
      this.wrap = wrap;
      this.canvas = canvas;
      this.overlay = overlay;
      this.ctx = canvas.getContext("2d");
      this.octx = overlay.getContext("2d");
      this.model = null;
      this.cx = 0; this.cy = 0; this.s = 1; // view centre (world) and pixels per world unit
      this.fitScale = 1;
      this.W = 0; this.H = 0; this.dpr = 1;
      this.hover = -1;
      this.pending = false;
      this.tiles = new Map(); // "z/x/y" -> Image, oldest first
      this.tileUrl = null;
      this.onPick = null; // set while picking home: called with a site index
      this.onSelect = null; // a click on a site: called with its route (or -1)
      this.stats = { draws: 0, lastDrawMs: 0, sitesDrawn: 0, routesDrawn: 0, tourVersion: null };
      new ResizeObserver(() => this.resize()).observe(wrap);
      this.bindInput();
      this.resize();
    }

    resize() {
      const r = this.wrap.getBoundingClientRect();
      this.dpr = window.devicePixelRatio || 1;
      this.W = Math.max(1, Math.round(r.width));
      this.H = Math.max(1, Math.round(r.height));
      for (const c of [this.canvas, this.overlay]) {
        c.width = Math.round(this.W * this.dpr);
        c.height = Math.round(this.H * this.dpr);
      }
      this.drawNow();
      this.drawOverlay();
    }

    setModel(m, fit = true) {
      this.model = m;
      this.hover = -1;
      if (fit) this.fit();
      this.drawNow();
      this.drawOverlay();
    }

    fit() {
      const g = this.model && this.model.grid;
      if (!g) return;
      const pad = 36;
      const w = g.x1 - g.x0, h = g.y1 - g.y0;
      const sx = (this.W - 2 * pad) / Math.max(w, 1e-12), sy = (this.H - 2 * pad) / Math.max(h, 1e-12);
      let s = Math.min(sx, sy);
      if (!Number.isFinite(s) || (w === 0 && h === 0)) s = this.model.kind === "geo" ? 2 ** 16 : 1;
      this.s = this.fitScale = s;
      this.cx = (g.x0 + g.x1) / 2;
      this.cy = (g.y0 + g.y1) / 2;
    }

    zoom(f, px = this.W / 2, py = this.H / 2) {
      const wx = this.cx + (px - this.W / 2) / this.s, wy = this.cy + (py - this.H / 2) / this.s;
      const s = Math.min(this.fitScale * 1e5, Math.max(this.fitScale / 50, this.s * f));
      this.s = s;
      this.cx = wx - (px - this.W / 2) / s;
      this.cy = wy - (py - this.H / 2) / s;
      this.requestDraw();
    }

    toWorld(px, py) {
      return [this.cx + (px - this.W / 2) / this.s, this.cy + (py - this.H / 2) / this.s];
    }

    bindInput() {
      const c = this.canvas;
      let down = null; // {x, y, cx, cy, moved}
      c.addEventListener("wheel", (e) => {
        e.preventDefault();
        const r = c.getBoundingClientRect();
        // deltaMode 1 (lines) on some mice: about 16 px a line.
        const dy = e.deltaMode === 1 ? e.deltaY * 16 : e.deltaY;
        this.zoom(Math.exp(-dy * 0.0015), e.clientX - r.left, e.clientY - r.top);
      }, { passive: false });
      c.addEventListener("pointerdown", (e) => {
        if (e.button !== 0) return;
        c.setPointerCapture(e.pointerId);
        down = { x: e.clientX, y: e.clientY, cx: this.cx, cy: this.cy, moved: false };
      });
      c.addEventListener("pointermove", (e) => {
        const r = c.getBoundingClientRect();
        if (down) {
          const dx = e.clientX - down.x, dy = e.clientY - down.y;
          if (!down.moved && Math.hypot(dx, dy) > 3) {
            down.moved = true;
            c.classList.add("dragging");
            this.setHover(-1);
          }
          if (down.moved) {
            this.cx = down.cx - dx / this.s;
            this.cy = down.cy - dy / this.s;
            this.requestDraw();
          }
          return;
        }
        this.hoverAt(e.clientX - r.left, e.clientY - r.top);
      });
      const up = (e) => {
        if (!down) return;
        const click = !down.moved;
        down = null;
        c.classList.remove("dragging");
        if (!click) return;
        const r = c.getBoundingClientRect();
        const i = this.siteAt(e.clientX - r.left, e.clientY - r.top);
        if (this.onPick) {
          if (i >= 0) this.onPick(i);
        } else if (this.onSelect && this.model && this.model.routes.length > 1) {
          this.onSelect(i >= 0 ? this.model.siteRoute[i] : -1);
        }
      };
      c.addEventListener("pointerup", up);
      c.addEventListener("pointercancel", () => { down = null; c.classList.remove("dragging"); });
      c.addEventListener("pointerleave", () => { if (!down) this.setHover(-1); });
      c.addEventListener("dblclick", (e) => {
        const r = c.getBoundingClientRect();
        this.zoom(2, e.clientX - r.left, e.clientY - r.top);
      });
    }

    siteAt(px, py) {
      if (!this.model) return -1;
      const [x, y] = this.toWorld(px, py);
      return nearest(this.model, x, y, 8 / this.s);
    }

    hoverAt(px, py) {
      this.setHover(this.siteAt(px, py), px, py);
    }

    setHover(i, px, py) {
      const tip = $("#tooltip");
      if (i < 0) {
        tip.hidden = true;
        if (this.hover !== -1) { this.hover = -1; this.drawOverlay(); }
        return;
      }
      tip.style.left = `${px}px`;
      tip.style.top = `${py}px`;
      // Near the right or bottom edge the tooltip opens to the other side of the cursor.
      tip.classList.toggle("flip-x", px > this.W - 240);
      tip.classList.toggle("flip-y", py > this.H - 90);
      if (i === this.hover) return;
      this.hover = i;
      tip.replaceChildren(...describeSite(this.model, i));
      tip.hidden = false;
      this.drawOverlay();
    }

    /** Coalesce redraws (pan, zoom, tile loads) into one per animation frame. */
    requestDraw() {
      if (this.pending) return;
      this.pending = true;
      requestAnimationFrame(() => {
        this.pending = false;
        this.drawNow();
        this.drawOverlay();
      });
    }

    /** Draw everything now; returns the milliseconds it took. */
    drawNow() {
      const t0 = performance.now();
      const ctx = this.ctx, m = this.model;
      ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
      ctx.fillStyle = MAP_BG;
      ctx.fillRect(0, 0, this.W, this.H);
      this.stats.sitesDrawn = 0;
      this.stats.routesDrawn = 0;
      if (m) {
        if (m.kind === "geo" && this.tileUrl) this.drawTiles(ctx);
        if (m.routes.length) this.drawRoutes(ctx, m);
        else if (m.tour) this.drawTour(ctx, m);
        this.drawSites(ctx, m);
        this.drawDepots(ctx, m);
      }
      this.updateScale();
      const ms = performance.now() - t0;
      this.stats.draws++;
      this.stats.lastDrawMs = ms;
      this.stats.tourVersion = m ? m.tourVersion : null;
      return ms;
    }

    /** The screen transform (x * s + ox, y * s + oy), as locals for the hot loops below. */
    tx() {
      const s = this.s, ox = this.W / 2 - this.cx * s, oy = this.H / 2 - this.cy * s;
      return [s, ox, oy];
    }

    lineWidth(m) {
      return m.n > 5000 ? 1 : m.n > 500 ? 1.4 : 2;
    }

    drawRoutes(ctx, m) {
      const [s, ox, oy] = this.tx();
      const wx = m.wx, wy = m.wy;
      ctx.lineJoin = "round";
      ctx.lineWidth = this.lineWidth(m);
      m.routes.forEach((r, k) => {
        const idx = r.idx;
        if (idx.length < 2) return;
        ctx.globalAlpha = m.selected >= 0 && m.selected !== k ? 0.15 : 0.9;
        ctx.strokeStyle = r.colour;
        ctx.beginPath();
        ctx.moveTo(wx[idx[0]] * s + ox, wy[idx[0]] * s + oy);
        for (let j = 1; j < idx.length; j++) ctx.lineTo(wx[idx[j]] * s + ox, wy[idx[j]] * s + oy);
        if (r.closed) ctx.closePath();
        ctx.stroke();
        this.stats.routesDrawn++;
      });
      ctx.globalAlpha = 1;
    }

    drawTour(ctx, m) {
      const [s, ox, oy] = this.tx();
      const t = m.tour, wx = m.wx, wy = m.wy;
      if (t.length < 2) return;
      ctx.lineJoin = "round";
      ctx.lineWidth = this.lineWidth(m);
      ctx.strokeStyle = "#2f5fa8";
      ctx.globalAlpha = 0.85;
      ctx.beginPath();
      ctx.moveTo(wx[t[0]] * s + ox, wy[t[0]] * s + oy);
      for (let j = 1; j < t.length; j++) ctx.lineTo(wx[t[j]] * s + ox, wy[t[j]] * s + oy);
      ctx.closePath();
      ctx.stroke();
      ctx.globalAlpha = 1;
      this.stats.routesDrawn = 1;
    }

    siteSize(m) {
      // Smaller dots for dense sets; they grow a little as one zooms in.
      const base = m.n > 5000 ? 1.2 : m.n > 1000 ? 1.8 : m.n > 200 ? 2.6 : 3.6;
      return base * Math.min(3, Math.max(1, Math.sqrt(this.s / this.fitScale)));
    }

    drawSites(ctx, m) {
      const [s, ox, oy] = this.tx();
      const wx = m.wx, wy = m.wy, W = this.W, H = this.H;
      const r = this.siteSize(m), d = 2 * r;
      const groups = m.routes.length ? m.routes.length : 0;
      // One path per colour (route), squares for speed: a 20k-site set is 20k rect() calls
      // and ~100 fills, not 20k fills.
      const paths = [];
      for (let k = 0; k <= groups; k++) paths.push(new Path2D());
      let drawn = 0;
      for (let i = 0; i < m.n; i++) {
        const x = wx[i] * s + ox, y = wy[i] * s + oy;
        if (!(x > -d && x < W + d && y > -d && y < H + d)) continue; // off view (or NaN)
        if (m.depot && m.depot[i]) continue; // depots are drawn on top
        const k = m.siteRoute ? m.siteRoute[i] : -1;
        paths[k >= 0 ? k + 1 : 0].rect(x - r, y - r, d, d);
        drawn++;
      }
      ctx.fillStyle = m.tour ? "#203040" : "#3b4654";
      ctx.fill(paths[0]);
      for (let k = 0; k < groups; k++) {
        ctx.globalAlpha = m.selected >= 0 && m.selected !== k ? 0.2 : 1;
        ctx.fillStyle = m.routes[k].colour;
        ctx.fill(paths[k + 1]);
      }
      ctx.globalAlpha = 1;
      this.stats.sitesDrawn = drawn;
    }

    drawDepots(ctx, m) {
      const [s, ox, oy] = this.tx();
      if (m.depot) {
        ctx.fillStyle = "#ffffff";
        ctx.strokeStyle = "#1d2733";
        ctx.lineWidth = 1.5;
        for (let i = 0; i < m.n; i++) {
          if (!m.depot[i] || i === m.home) continue;
          const x = m.wx[i] * s + ox, y = m.wy[i] * s + oy;
          ctx.fillRect(x - 4, y - 4, 8, 8);
          ctx.strokeRect(x - 4, y - 4, 8, 8);
        }
      }
      if (m.home >= 0 && m.home < m.n && Number.isFinite(m.wx[m.home])) {
        drawHome(ctx, m.wx[m.home] * s + ox, m.wy[m.home] * s + oy);
      }
    }

    /** {z}/{x}/{y} tiles under geographic sites, when DTTGF_TILE_URL is set. */
    drawTiles(ctx) {
      const z = Math.max(0, Math.min(19, Math.round(Math.log2(this.s))));
      const N = 2 ** z, size = WORLD / N, px = size * this.s;
      const [wx0, wy0] = this.toWorld(0, 0), [wx1, wy1] = this.toWorld(this.W, this.H);
      const tx0 = Math.floor(wx0 / size), tx1 = Math.floor(wx1 / size);
      const ty0 = Math.max(0, Math.floor(wy0 / size)), ty1 = Math.min(N - 1, Math.floor(wy1 / size));
      if ((tx1 - tx0 + 1) * (ty1 - ty0 + 1) > 400) return;
      const [s, ox, oy] = this.tx();
      for (let ty = ty0; ty <= ty1; ty++) {
        for (let tx = tx0; tx <= tx1; tx++) {
          const img = this.tile(z, ((tx % N) + N) % N, ty);
          // +0.5 px: no hairline seams between neighbouring tiles.
          if (img.complete && img.naturalWidth) ctx.drawImage(img, tx * size * s + ox, ty * size * s + oy, px + 0.5, px + 0.5);
        }
      }
    }

    tile(z, x, y) {
      const key = `${z}/${x}/${y}`;
      let img = this.tiles.get(key);
      if (img) {
        this.tiles.delete(key); // re-insert: the Map's order is least recently used first
        this.tiles.set(key, img);
        return img;
      }
      img = new Image();
      const src = this.tileUrl.replace("{z}", z).replace("{x}", x).replace("{y}", y);
      // Asked for with CORS first, so that the canvas stays readable (most tile servers
      // send Access-Control-Allow-Origin); a server that does not still gets its tiles
      // shown, at the price of a canvas that scripts can no longer read.
      img.crossOrigin = "anonymous";
      img.onload = () => this.requestDraw();
      img.onerror = () => {
        if (img.crossOrigin === null) return;
        img.onerror = null;
        img.removeAttribute("crossorigin");
        img.src = src;
      };
      img.src = src;
      this.tiles.set(key, img);
      while (this.tiles.size > 512) this.tiles.delete(this.tiles.keys().next().value);
      return img;
    }

    /** A scale bar of a round length, at the view's centre (Web Mercator: its latitude). */
    updateScale() {
      const box = $("#scale");
      const m = this.model;
      if (!m || !m.grid) { box.hidden = true; return; }
      let mPerPx = 1 / this.s;
      if (m.kind === "geo") {
        const lat = inverseLat(this.cy);
        mPerPx = (2 * Math.PI * R_EARTH * Math.cos((lat * Math.PI) / 180)) / (WORLD * this.s);
      }
      const target = mPerPx * 120;
      const p = 10 ** Math.floor(Math.log10(target));
      const len = [5, 2, 1].map((f) => f * p).find((v) => v <= target) || p;
      $("#scale-bar").style.width = `${(len / mPerPx).toFixed(0)}px`;
      $("#scale-label").textContent = len >= 1000 ? `${len / 1000} km` : `${len} ${m.kind === "geo" ? "m" : "m (x/y)"}`;
      box.hidden = false;
    }

    /** Hover: a ring around the site and, with several routes, its route drawn bold. */
    drawOverlay() {
      const ctx = this.octx, m = this.model;
      ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
      ctx.clearRect(0, 0, this.W, this.H);
      if (!m || this.hover < 0) return;
      const [s, ox, oy] = this.tx();
      const i = this.hover;
      const k = m.siteRoute ? m.siteRoute[i] : -1;
      if (k >= 0 && m.routes.length > 1) {
        const r = m.routes[k];
        ctx.strokeStyle = r.colour;
        ctx.lineWidth = 3.5;
        ctx.lineJoin = "round";
        ctx.beginPath();
        ctx.moveTo(m.wx[r.idx[0]] * s + ox, m.wy[r.idx[0]] * s + oy);
        for (let j = 1; j < r.idx.length; j++) ctx.lineTo(m.wx[r.idx[j]] * s + ox, m.wy[r.idx[j]] * s + oy);
        if (r.closed) ctx.closePath();
        ctx.stroke();
      }
      const x = m.wx[i] * s + ox, y = m.wy[i] * s + oy;
      ctx.lineWidth = 2;
      ctx.strokeStyle = "#ffffff";
      ctx.beginPath();
      ctx.arc(x, y, 7, 0, 2 * Math.PI);
      ctx.stroke();
      ctx.strokeStyle = "#111820";
      ctx.lineWidth = 1.5;
      ctx.beginPath();
      ctx.arc(x, y, 8.5, 0, 2 * Math.PI);
      ctx.stroke();
    }
  }

  /** Home: a black-edged white diamond with a dark centre, drawn over everything. */
  function drawHome(ctx, x, y) {
    ctx.save();
    ctx.translate(x, y);
    ctx.rotate(Math.PI / 4);
    ctx.fillStyle = "#ffffff";
    ctx.strokeStyle = "#111820";
    ctx.lineWidth = 2;
    ctx.fillRect(-7, -7, 14, 14);
    ctx.strokeRect(-7, -7, 14, 14);
    ctx.fillStyle = "#111820";
    ctx.fillRect(-3, -3, 6, 6);
    ctx.restore();
  }

  const siteName = (m, i) => (m.ids ? String(m.ids[i]) : `#${i}`);

  /** The tooltip of site i: its id and its place in its route (or in the best tour). */
  function describeSite(m, i) {
    const out = [el("b", { text: siteName(m, i) })];
    const line = (text) => { out.push(el("br"), el("span", { class: "muted", text })); };
    if (i === m.home) line("home");
    if (m.routes.length && m.siteRoute) {
      const k = m.siteRoute[i];
      if (k >= 0) {
        const r = m.routes[k];
        line(`route ${k} · ${r.vehicle}${r.sortie !== undefined ? `, sortie ${r.sortie}` : ""}`);
        line(`stop ${m.sitePos[i] + 1} of ${r.waypoints[1] - r.waypoints[0]}`);
      } else if (m.depot && m.depot[i]) {
        const n = m.routes.filter((r) => r.idx[0] === i || r.idx[r.idx.length - 1] === i).length;
        line(`depot of ${n} route${n === 1 ? "" : "s"}`);
      }
    } else if (m.tour && m.tourPos && m.tourPos[i] >= 0) {
      line(`best tour so far: stop ${m.tourPos[i] + 1} of ${m.tour.length}`);
    }
    return out;
  }

  // ------------------------------------------------------------------ application state
  const S = {
    config: null,
    catalog: null,
    sites: null, // {kind, n, list (Site objects for a PlanRequest), ids, coords, name}
    model: null, // what the map draws
    job: null, // the open job: {id, sites (when submitted here), view, bestVersion, result, kind}
    jobs: [], // the recent-jobs list, newest first
    jobsCursor: null,
    jobsById: new Map(),
    submitted: new Map(), // job id -> the sites object it was submitted with
  };
  let map = null;

  // ------------------------------------------------------------------ sites
  function typeFor(name, text) {
    if (/\.(geo)?json$/i.test(name || "")) return "application/geo+json";
    if (text !== undefined && /^\s*[{[]/.test(text)) return "application/geo+json";
    return "text/csv";
  }

  async function loadSites(body, contentType, name) {
    const summary = $("#sites-summary");
    summary.textContent = `reading ${name}…`;
    showProblem($("#sites-problem"), null);
    $("#rejected-box").hidden = true;
    let res;
    try {
      res = await api.post("/v1/sites/parse?format=auto", body, contentType);
    } catch (err) {
      summary.textContent = "";
      showProblem($("#sites-problem"), err, `${name}: `);
      return;
    }
    // Sites as the API gave them, without its null fields (a smaller job body).
    const list = res.sites.map((site) => Object.fromEntries(Object.entries(site).filter(([, v]) => v !== null)));
    const kind = res.kind;
    const ids = list.length && list[0].id !== undefined && list[0].id !== null ? list.map((s) => s.id) : null;
    const coords = list.map((s) => (kind === "geo" ? [s.lat, s.lon] : [s.x, s.y]));
    S.sites = { kind, n: res.n, list, ids, coords, name };
    summary.replaceChildren(
      el("b", { text: count(res.n) }), ` ${kind === "geo" ? "lat/lon" : "x/y"} sites from `,
      el("code", { text: name }),
      res.n_rejected ? el("span", { class: "muted", text: ` · ${count(res.n_rejected)} rejected` }) : "",
    );
    showRejected(res.rejected || [], res.n_rejected || 0);
    $("#home").value = "";
    $("#home").classList.remove("invalid");
    showSitesModel();
    updateSubmit();
  }

  function showRejected(rows, total) {
    const box = $("#rejected-box");
    if (!total) { box.hidden = true; return; }
    $("#rejected-summary").textContent = `${count(total)} row${total === 1 ? "" : "s"} rejected` +
      (rows.length < total ? ` (first ${count(rows.length)} shown)` : "");
    $("#rejected tbody").replaceChildren(...rows.map((r) => el("tr", {},
      el("td", {}, el("code", { text: rejectedWhere(r.field) })), el("td", { text: r.detail ?? "" }))));
    box.hidden = false;
    box.open = true;
  }

  /** Where a rejected row is, for people: the API's upload:LINE or upload:features[K]. */
  function rejectedWhere(field) {
    const f = String(field ?? "");
    let m = /^upload:(\d+)$/.exec(f);
    if (m) return `line ${m[1]}`;
    m = /^upload:features\[(\d+)\]$/.exec(f);
    if (m) return `feature ${m[1]}`;
    return f;
  }

  /** Draw the loaded sites alone (no job yet). */
  function showSitesModel() {
    const s = S.sites;
    S.model = makeModel(s.kind, s.coords, s.ids, homeIndex());
    map.setModel(S.model, true);
    $("#map-empty").hidden = true;
    updateLegend();
  }

  function updateLegend() {
    const m = S.model, box = $("#map-legend");
    if (!m) { box.hidden = true; return; }
    const parts = [el("b", { text: count(m.n) }), ` sites · ${m.kind === "geo" ? "lat/lon, Web Mercator" : "x/y, equal axes"}`];
    if (m.routes.length) parts.push(el("br"), `${count(m.routes.length)} route${m.routes.length === 1 ? "" : "s"} · ◆ home`);
    else if (m.tour) parts.push(el("br"), `best tour so far (version ${m.tourVersion}) · ◆ home`);
    else parts.push(el("br"), "◆ home");
    box.replaceChildren(...parts);
    box.hidden = false;
  }

  /** The home input as a 0-based site index (empty: the first site), or -1 when unknown. */
  function homeIndex() {
    const s = S.sites;
    const text = $("#home").value.trim();
    if (!s || !text) return 0;
    if (s.ids) {
      const i = s.ids.findIndex((id) => String(id) === text);
      if (i >= 0) return i;
    }
    if (!s.ids && /^\d+$/.test(text) && Number(text) < s.n) return Number(text);
    return -1;
  }

  function onHomeChange() {
    const i = homeIndex();
    $("#home").classList.toggle("invalid", i < 0);
    if (S.model && S.sites && i >= 0 && !S.model.routes.length && !S.model.tour) {
      S.model.home = i;
      map.drawNow();
    }
    updateSubmit();
  }

  function togglePick(on) {
    const b = $("#home-pick");
    b.classList.toggle("active", on);
    map.canvas.classList.toggle("picking", on);
    map.onPick = on ? (i) => {
      if (!S.sites || !S.model || S.model.n !== S.sites.n) return;
      $("#home").value = S.sites.ids ? String(S.sites.ids[i]) : String(i);
      togglePick(false);
      if (S.model.routes.length || S.model.tour) showSitesModel();
      onHomeChange();
    } : null;
  }

  // ------------------------------------------------------------------ plan form
  function addVehicle(v = {}) {
    const node = $("#vehicle-template").content.firstElementChild.cloneNode(true);
    if (v.id) $(".vt-id", node).value = v.id;
    if (v.count) $(".vt-count", node).value = v.count;
    if (v.max_distance_m) $(".vt-range", node).value = v.max_distance_m;
    if (v.max_sites) $(".vt-max-sites", node).value = v.max_sites;
    if (v.speed_m_s) $(".vt-speed", node).value = v.speed_m_s;
    if (v.end === null) $(".vt-end", node).value = "open";
    $(".vt-remove", node).addEventListener("click", () => { node.remove(); renumberVehicles(); });
    $("#vehicles").append(node);
    renumberVehicles();
  }

  function renumberVehicles() {
    const all = [...document.querySelectorAll("#vehicles .vehicle")];
    all.forEach((f, k) => {
      $(".vt-index", f).textContent = String(k);
      $(".vt-remove", f).hidden = all.length === 1;
    });
  }

  /** The vehicles of the form, as the API's VehicleSpec objects (blank fields left out). */
  function vehicleSpecs() {
    return [...document.querySelectorAll("#vehicles .vehicle")].map((f) => {
      const v = {};
      const num = (cls) => { const t = $(cls, f).value.trim(); return t === "" ? null : Number(t); };
      const id = $(".vt-id", f).value.trim();
      if (id) v.id = id;
      v.count = num(".vt-count") ?? 1;
      if (num(".vt-range") !== null) v.max_distance_m = num(".vt-range");
      if (num(".vt-max-sites") !== null) v.max_sites = num(".vt-max-sites");
      if (num(".vt-speed") !== null) v.speed_m_s = num(".vt-speed");
      v.end = $(".vt-end", f).value === "open" ? null : "start";
      return v;
    });
  }

  function planRequest() {
    const s = S.sites;
    const body = { sites: s.list, solver: $("#solver").value, decoder: $("#decoder").value };
    const tl = $("#time-limit").value.trim();
    if (tl !== "") body.time_limit_s = Number(tl);
    const h = homeIndex();
    if ($("#home").value.trim() !== "") body.home = s.ids ? s.ids[h] : h;
    if ($("#fleet-on").checked) {
      body.vehicles = vehicleSpecs();
      body.objective = $("#objective").value;
    }
    return body;
  }

  function updateSubmit() {
    const b = $("#submit"), note = $("#submit-note");
    if (!S.sites) { b.disabled = true; note.textContent = "load sites first"; return; }
    if (homeIndex() < 0) { b.disabled = true; note.textContent = "home is not a site id"; return; }
    b.disabled = false;
    note.textContent = `${count(S.sites.n)} sites`;
  }

  /** Mark the input a problem's field names (vehicles[K].name or a top-level field). */
  function markField(field) {
    document.querySelectorAll(".invalid").forEach((e) => e.classList.remove("invalid"));
    if (!field) return;
    // The API names list items vehicles[0].max_sites (vehicles.0.max_sites accepted too).
    const veh = /^vehicles(?:\[(\d+)\]|\.(\d+))\.(\w+)/.exec(field);
    let input = null;
    if (veh) {
      const cls = { id: ".vt-id", count: ".vt-count", max_distance_m: ".vt-range", max_sites: ".vt-max-sites",
        speed_m_s: ".vt-speed", end: ".vt-end" }[veh[3]];
      const f = document.querySelectorAll("#vehicles .vehicle")[Number(veh[1] ?? veh[2])];
      input = f && cls ? $(cls, f) : null;
    } else {
      input = $(`[data-field="${field.split(".")[0]}"]`);
    }
    if (input) input.classList.add("invalid");
  }

  async function submit(e) {
    e.preventDefault();
    if (!S.sites) return;
    const box = $("#submit-problem");
    showProblem(box, null);
    markField(null);
    const b = $("#submit");
    b.disabled = true;
    $("#submit-note").textContent = "submitting…";
    const sites = S.sites;
    try {
      const res = await api.postJson("/v1/jobs", planRequest());
      S.submitted.set(res.job_id, sites);
      openJob(res.job_id);
      $("#job-card").scrollIntoView({ block: "nearest", behavior: "smooth" });
      refreshJobs();
    } catch (err) {
      showProblem(box, err);
      markField(err.field);
    } finally {
      updateSubmit();
    }
  }

  // ------------------------------------------------------------------ job
  function openJob(id) {
    // Pollers hold their job object: one that is no longer S.job stops.
    const job = { id, view: null, bestVersion: -1, result: null,
      sites: S.submitted.get(id) || null };
    S.job = job;
    history.replaceState(null, "", `#job=${encodeURIComponent(id)}`);
    $("#job-card").hidden = false;
    $("#result-card").hidden = true;
    $("#job-id").textContent = id.slice(0, 12);
    $("#job-id").title = id;
    for (const k of ["#job-fraction", "#job-best", "#job-elapsed", "#job-tour"]) $(k).textContent = "—";
    $("#job-bar").style.width = "0";
    setStatus("queued", "");
    showProblem($("#job-problem"), null);
    if (job.sites) {
      // Our own job: draw its sites now and the best tour as it improves.
      if (S.sites !== job.sites) S.sites = job.sites;
      showSitesModel();
    } else {
      // Another client's job (or one from before a reload): fetch its sites
      // (GET /v1/jobs/{id}/sites) so its best tour can be drawn while it runs.
      S.model = null;
      map.setModel(null, false);
      updateLegend();
      const empty = $("#map-empty");
      empty.textContent = "loading this job's sites…";
      empty.hidden = false;
      fetchJobSites(job);
    }
    markCurrentJob();
    poll(job);
  }

  async function fetchJobSites(job) {
    let res;
    try {
      res = await api.get(`/v1/jobs/${encodeURIComponent(job.id)}/sites`);
    } catch (err) {
      if (job === S.job && !job.result) {
        $("#map-empty").textContent = "This job's routes are drawn when it has a result.";
      }
      return;
    }
    if (job !== S.job || job.result) return;
    job.sites = { kind: res.kind, n: res.n_sites, list: null, ids: res.ids,
      coords: res.coordinates, name: `job ${job.id.slice(0, 12)}` };
    S.model = makeModel(res.kind, res.coordinates, res.ids, 0);
    map.setModel(S.model, true);
    $("#map-empty").hidden = true;
    updateLegend();
    job.bestVersion = -1; // draw the latest tour at the next poll
  }

  function setStatus(status, stage) {
    const pill = $("#job-status");
    pill.textContent = status;
    pill.className = `pill ${status}`;
    $("#job-stage").textContent = stage || "";
    $("#cancel").disabled = TERMINAL.has(status);
  }

  async function poll(job) {
    if (job !== S.job) return;
    let view;
    try {
      view = await api.get(`/v1/jobs/${encodeURIComponent(job.id)}`);
    } catch (err) {
      if (job !== S.job) return;
      showProblem($("#job-problem"), err);
      if (err.status !== 404) setTimeout(() => poll(job), POLL_MS * 4);
      return;
    }
    if (job !== S.job) return;
    job.view = view;
    showProblem($("#job-problem"), null);
    showView(view);
    const p = view.progress || {};
    if (!TERMINAL.has(view.status) && job.sites && typeof p.tour_version === "number" && p.tour_version > job.bestVersion) {
      await fetchBest(job);
    }
    if (TERMINAL.has(view.status)) {
      if (view.error && view.status === "failed") {
        showProblem($("#job-problem"), { detail: view.error.message }, `${view.error.type}: `);
      } else if (view.error) {
        $("#job-stage").textContent = view.error.message; // e.g. "cancelled while queued"
      }
      await fetchResult(job);
      refreshJobs();
      return;
    }
    setTimeout(() => poll(job), POLL_MS);
  }

  function showView(v) {
    const p = v.progress || {};
    const listed = S.jobsById.get(v.job_id);
    if (listed && listed.status !== v.status) {
      // The recent-jobs list follows the open job without waiting for its next refresh.
      listed.status = v.status;
      renderJobs();
    }
    setStatus(v.status, p.stage ? `stage: ${p.stage}` : "");
    const f = Math.max(0, Math.min(1, p.fraction || 0));
    $("#job-bar").style.width = `${(f * 100).toFixed(1)}%`;
    $("#job-fraction").textContent = `${(f * 100).toFixed(0)}%`;
    $("#job-best").textContent = fmtLength(p.best_length_m);
    $("#job-elapsed").textContent = p.elapsed_s !== undefined ? `${p.elapsed_s.toFixed(1)} s` : "—";
  }

  /** The best tour so far (GET /v1/jobs/{id}/best), drawn over the job's sites. */
  async function fetchBest(job) {
    let best;
    try {
      best = await api.get(`/v1/jobs/${encodeURIComponent(job.id)}/best`);
    } catch (err) {
      return; // 409 until a tour exists; the next poll tries again
    }
    if (job !== S.job || job.result || !best || best.version <= job.bestVersion) return;
    job.bestVersion = best.version;
    if (!S.model || S.model.n !== (best.tour_indices || []).length) return;
    // The published tour starts at home: a job opened from the list learns it here.
    if (!S.submitted.has(job.id) && best.tour_indices.length) S.model.home = best.tour_indices[0];
    setTour(S.model, Int32Array.from(best.tour_indices), best.version);
    map.drawNow();
    map.drawOverlay();
    $("#job-tour").textContent = `version ${best.version} · ${fmtLength(best.length_m)}`;
    updateLegend();
  }

  async function fetchResult(job) {
    const v = job.view;
    if (v.status === "failed") return;
    let res;
    try {
      res = await api.get(`/v1/jobs/${encodeURIComponent(job.id)}/result`);
    } catch (err) {
      if (job === S.job && err.status !== 409) showProblem($("#job-problem"), err);
      return;
    }
    if (job !== S.job) return;
    job.result = res;
    showResult(job, res);
  }

  /** Number of waypoints of a route: its sites without the start (and the end depot). */
  function waypointSpan(r) {
    const endDepot = !r.closed && !r.open_path && r.sites.length > 1;
    return [1, r.sites.length - (endDepot ? 1 : 0)];
  }

  function showResult(job, res) {
    const known = S.jobsById.get(job.id);
    let m;
    if (job.sites && job.sites.n === res.n_sites) {
      m = makeModel(job.sites.kind, job.sites.coords, job.sites.ids, res.tour_indices[0] ?? 0);
    } else {
      // Not submitted from this page: place the sites from the routes' coordinates.
      const coords = new Array(res.n_sites), ids = new Array(res.n_sites);
      let anyId = false;
      for (const r of res.routes) {
        r.site_indices.forEach((i, j) => {
          coords[i] = r.coordinates[j];
          ids[i] = r.sites[j];
          if (r.sites[j] !== i) anyId = true;
        });
      }
      const kind = (known && known.kind) || guessKind(res.routes);
      m = makeModel(kind, coords, anyId ? ids : null, res.tour_indices[0] ?? 0);
    }
    setRoutes(m, res.routes.map((r) => ({ idx: Int32Array.from(r.site_indices), closed: r.closed,
      waypoints: waypointSpan(r), vehicle: r.vehicle, sortie: r.sortie })));
    S.model = m;
    map.setModel(m, !job.sites);
    $("#map-empty").hidden = true;
    updateLegend();
    $("#job-tour").textContent = res.routes.length === 1 ? "final tour" : `${res.routes.length} routes`;
    renderRouteTable(res, m);
    renderTotals(res);
    job.kind = m.kind;
    renderDownloads(job, res);
    $("#result-card").hidden = false;
  }

  function guessKind(routes) {
    for (const r of routes) for (const c of r.coordinates) if (Math.abs(c[0]) > 90 || Math.abs(c[1]) > 180) return "planar";
    return "geo";
  }

  function renderTotals(res) {
    const t = res.totals;
    const parts = [el("b", { text: fmtLength(t ? t.length_m : res.length_m) }), " in total"];
    if (t) parts.push(` · ${count(t.n_routes)} route${t.n_routes === 1 ? "" : "s"}, ${count(t.n_vehicles_used)} vehicle${t.n_vehicles_used === 1 ? "" : "s"}`,
      ` · longest ${fmtLength(t.max_route_m)}`);
    parts.push(el("br"), el("span", { class: "muted", text: `${count(res.n_sites)} sites · ${res.solver} / ${res.decoder} · ${res.objective} · ${res.status}` }));
    $("#totals").replaceChildren(...parts);
  }

  function renderRouteTable(res, m) {
    const rows = res.routes.map((r, k) => {
      const [a, b] = waypointSpan(r);
      const tr = el("tr", { "data-route": k },
        el("td", {}, el("span", { class: "swatch" })),
        el("td", { text: r.vehicle }),
        el("td", { class: "num", text: String(r.sortie) }),
        el("td", { class: "num", text: count(b - a), "data-value": b - a }),
        el("td", { class: "num", text: fmtLength(r.length_m), "data-value": r.length_m }),
        el("td", { class: "num", text: fmtDuration(r.duration_s), "data-value": r.duration_s ?? "" }));
      tr.querySelector(".swatch").style.background = m.routes[k].colour;
      tr.addEventListener("click", () => selectRoute(m.selected === k ? -1 : k));
      return tr;
    });
    $("#routes tbody").replaceChildren(...rows);
  }

  function selectRoute(k) {
    const m = S.model;
    if (!m) return;
    m.selected = k;
    document.querySelectorAll("#routes tbody tr").forEach((tr) => tr.classList.toggle("selected", Number(tr.dataset.route) === k));
    if (k >= 0) {
      const row = $(`#routes tbody tr[data-route="${k}"]`);
      if (row) row.scrollIntoView({ block: "nearest" });
      $("#export-route").value = String(k);
    }
    updateDownload();
    map.drawNow();
  }

  function renderDownloads(job, res) {
    const sel = $("#export-route");
    sel.replaceChildren(el("option", { value: "", text: res.routes.length > 1 ? "all routes" : "the route" }),
      ...(res.routes.length > 1 ? res.routes.map((r, k) => el("option", { value: String(k), text: `route ${k}: ${r.vehicle} #${r.sortie}` })) : []));
    const fmt = $("#export-format");
    for (const o of fmt.options) o.disabled = job.kind !== "geo" && GEO_ONLY.has(o.value);
    if (fmt.selectedOptions[0] && fmt.selectedOptions[0].disabled) fmt.value = "csv";
    updateDownload();
  }

  function updateDownload() {
    const job = S.job;
    const a = $("#download");
    if (!job || !job.result) return;
    const f = $("#export-format").value, route = $("#export-route").value;
    a.href = `/v1/jobs/${encodeURIComponent(job.id)}/result?format=${encodeURIComponent(f)}` + (route !== "" ? `&route=${route}` : "");
    const many = job.result.routes.length > 1 && route === "";
    const note = [];
    if (job.kind !== "geo") note.push("GeoJSON, .plan and waypoint files need lat/lon sites.");
    if (many && (f === "qgc-plan" || f === "wpl")) note.push("Several routes: a zip with one mission file per route.");
    $("#export-note").textContent = note.join(" ");
  }

  /** With an API key a plain link cannot send it: fetch the file and save it from a blob. */
  async function downloadWithKey(e) {
    if (!apiKey()) return; // the link's own download
    e.preventDefault();
    const a = e.currentTarget;
    try {
      const resp = await fetch(a.href, { headers: authHeaders() });
      if (!resp.ok) {
        const data = await resp.json().catch(() => null);
        if (resp.status === 401) askForKey(data && data.detail);
        throw new ApiError(resp.status, data || { detail: `HTTP ${resp.status}` });
      }
      const m = /filename="([^"]+)"/.exec(resp.headers.get("Content-Disposition") || "");
      const url = URL.createObjectURL(await resp.blob());
      const tmp = el("a", { href: url, download: m ? m[1] : "plan" });
      document.body.append(tmp);
      tmp.click();
      tmp.remove();
      setTimeout(() => URL.revokeObjectURL(url), 10000);
    } catch (err) {
      showProblem($("#job-problem"), err);
    }
  }

  function bindKeyForm() {
    const button = $("#key-button"), form = $("#key-form");
    const show = () => {
      button.classList.toggle("set", !!apiKey());
      button.textContent = apiKey() ? "API key ✓" : "API key";
    };
    button.addEventListener("click", () => { form.hidden = !form.hidden; if (!form.hidden) $("#api-key").focus(); });
    $("#key-remember").checked = !!localStorage.getItem(KEY_ITEM);
    form.addEventListener("submit", (e) => {
      e.preventDefault();
      setApiKey($("#api-key").value.trim(), $("#key-remember").checked);
      // Everything loaded so far (solvers, jobs) was loaded without the key.
      location.reload();
    });
    $("#key-forget").addEventListener("click", () => { setApiKey(""); location.reload(); });
    show();
  }

  async function cancelJob() {
    const job = S.job;
    if (!job) return;
    $("#cancel").disabled = true;
    try {
      const view = await api.del(`/v1/jobs/${encodeURIComponent(job.id)}`);
      if (job === S.job) showView(view);
    } catch (err) {
      showProblem($("#job-problem"), err);
      $("#cancel").disabled = false;
    }
  }

  // ------------------------------------------------------------------ recent jobs
  let jobsTimer = null;
  async function refreshJobs(more = false) {
    clearTimeout(jobsTimer);
    jobsTimer = setTimeout(() => refreshJobs(), LIST_MS);
    if (document.hidden && !more) return;
    const note = $("#jobs-note");
    let res;
    try {
      const cursor = more && S.jobsCursor ? `&cursor=${encodeURIComponent(S.jobsCursor)}` : "";
      res = await api.get(`/v1/jobs?limit=20${cursor}`);
    } catch (err) {
      note.textContent = err.status === 404 || err.status === 405
        ? "This API has no job list (GET /v1/jobs)." : `Job list: ${err.detail}`;
      return;
    }
    note.textContent = "";
    const fresh = res.jobs || [];
    S.jobs = more ? S.jobs.concat(fresh) : fresh;
    S.jobsCursor = res.next_cursor || null;
    for (const j of fresh) S.jobsById.set(j.job_id, j);
    renderJobs();
  }

  function renderJobs() {
    const items = S.jobs.map((j) => {
      const what = [`${count(j.n_sites ?? 0)} ${j.kind === "planar" ? "x/y" : "lat/lon"} sites`, `${j.solver}/${j.decoder}`];
      if (j.n_vehicles) what.push(`${j.n_vehicles} vehicle${j.n_vehicles === 1 ? "" : "s"}`);
      const li = el("li", { "data-job": j.job_id, title: j.job_id },
        el("span", { class: `pill ${j.status}`, text: j.status }),
        el("span", { class: "what", text: what.join(" · ") }),
        el("span", { class: "when", text: j.length_m ? fmtLength(j.length_m) : fmtAgo(j.created_at) }));
      li.addEventListener("click", () => openJob(j.job_id));
      return li;
    });
    $("#jobs").replaceChildren(...items);
    $("#jobs-more").hidden = !S.jobsCursor;
    if (!items.length && !$("#jobs-note").textContent) $("#jobs-note").textContent = "No jobs yet.";
    markCurrentJob();
  }

  function markCurrentJob() {
    document.querySelectorAll("#jobs li").forEach((li) => li.classList.toggle("current", !!S.job && li.dataset.job === S.job.id));
  }

  // ------------------------------------------------------------------ service readiness
  async function checkReady() {
    const box = $("#ready");
    try {
      const r = await api.get("/readyz");
      const n = r.workers || 0; // a count
      box.textContent = `ready · ${n} worker${n === 1 ? "" : "s"}` + (r.queued ? ` · ${r.queued} queued` : "");
      box.className = "ready ok";
      box.title = "GET /readyz: Redis reachable, a worker alive";
    } catch (err) {
      box.textContent = "not ready";
      box.title = err.detail;
      box.className = "ready bad";
    }
    setTimeout(checkReady, LIST_MS);
  }

  // ------------------------------------------------------------------ start-up
  function bindDrop(target) {
    target.addEventListener("dragover", (e) => { e.preventDefault(); target.classList.add("over"); });
    target.addEventListener("dragleave", () => target.classList.remove("over"));
    target.addEventListener("drop", (e) => {
      e.preventDefault();
      target.classList.remove("over");
      const f = e.dataTransfer && e.dataTransfer.files[0];
      if (f) loadSites(f, typeFor(f.name), f.name);
    });
  }

  function fillSelect(sel, infos, preferred) {
    sel.replaceChildren(...infos.map((i) => el("option", { value: i.name, text: i.kind && i.kind !== "decoder" ? `${i.name} (${i.kind})` : i.name, title: i.stops || "" })));
    if (infos.some((i) => i.name === preferred)) sel.value = preferred;
  }

  async function start() {
    map = new MapView($("#map-wrap"), $("#map"), $("#overlay"));
    map.onSelect = (k) => selectRoute(k);

    $("#file-input").addEventListener("change", (e) => {
      const f = e.target.files[0];
      if (f) loadSites(f, typeFor(f.name), f.name);
      e.target.value = ""; // the same file again fires change again
    });
    $("#paste-load").addEventListener("click", () => {
      const text = $("#paste").value;
      if (text.trim()) loadSites(text, typeFor("", text), "pasted text");
    });
    bindDrop($("#drop"));
    bindDrop($("#map-wrap"));
    $("#home").addEventListener("input", onHomeChange);
    $("#home-pick").addEventListener("click", () => togglePick(!map.onPick));
    $("#fleet-on").addEventListener("change", (e) => { $("#fleet").hidden = !e.target.checked; });
    $("#vehicle-add").addEventListener("click", () => addVehicle());
    $("#plan-form").addEventListener("submit", submit);
    $("#cancel").addEventListener("click", cancelJob);
    $("#export-format").addEventListener("change", updateDownload);
    $("#download").addEventListener("click", downloadWithKey);
    bindKeyForm();
    $("#export-route").addEventListener("change", () => {
      const v = $("#export-route").value;
      selectRoute(v === "" ? -1 : Number(v));
    });
    $("#jobs-refresh").addEventListener("click", () => refreshJobs());
    $("#jobs-more").addEventListener("click", () => refreshJobs(true));
    $("#zoom-in").addEventListener("click", () => map.zoom(1.6));
    $("#zoom-out").addEventListener("click", () => map.zoom(1 / 1.6));
    $("#zoom-fit").addEventListener("click", () => { map.fit(); map.requestDraw(); });
    document.addEventListener("visibilitychange", () => { if (!document.hidden) refreshJobs(); });
    addVehicle({ id: "drone", count: 2 });

    const [config, catalog] = await Promise.all([
      api.get("/console/config.json").catch(() => ({})),
      api.get("/v1/solvers").catch(() => ({ solvers: [], decoders: [] })),
    ]);
    S.config = config;
    S.catalog = catalog;
    $("#version").textContent = config.version ? `v${config.version}` : "";
    fillSelect($("#solver"), catalog.solvers, config.default_solver);
    fillSelect($("#decoder"), catalog.decoders, config.default_decoder);
    const tl = $("#time-limit");
    if (config.default_time_limit_s) tl.value = String(config.default_time_limit_s);
    if (config.max_time_limit_s) tl.max = String(config.max_time_limit_s);
    if (config.tile_url) {
      map.tileUrl = config.tile_url;
      if (config.tile_attribution) {
        $("#attribution").textContent = config.tile_attribution;
        $("#attribution").hidden = false;
      }
    }
    checkReady();
    refreshJobs();
    const m = /job=([^&]+)/.exec(location.hash);
    if (m) openJob(decodeURIComponent(m[1]));
    document.body.dataset.ready = "1";
  }

  // ------------------------------------------------------------------ hooks for tests and benchmarks
  /**
   * window.dttgfConsole.render({kind, sites: [[a, b], ...], routes: [[site indices], ...], home})
   * draws a synthetic data set as a result (no job needed) and returns the draw time in ms;
   * benchmarks/console_bench.py times 20,000 sites and 100 routes with it.
   */
  window.dttgfConsole = {
    background: MAP_BG,
    get stats() { return map ? map.stats : null; },
    get state() { return S; },
    get map() { return map; },
    render(data) {
      const m = makeModel(data.kind || "planar", data.sites, null, data.home ?? 0);
      if (data.routes) {
        setRoutes(m, data.routes.map((idx, k) => ({ idx: Int32Array.from(idx), closed: true,
          waypoints: [1, idx.length], vehicle: `v${k + 1}`, sortie: 0 })));
      }
      S.model = m;
      $("#map-empty").hidden = true;
      updateLegend();
      map.setModel(m, true); // fits the view and draws
      return map.stats.lastDrawMs;
    },
    /** Pixels of the map canvas that differ from the background colour. */
    paintedPixels() {
      const c = map.canvas;
      const d = map.ctx.getImageData(0, 0, c.width, c.height).data;
      const bg = [0xf3, 0xf5, 0xf7];
      let n = 0;
      for (let i = 0; i < d.length; i += 4) if (d[i] !== bg[0] || d[i + 1] !== bg[1] || d[i + 2] !== bg[2]) n++;
      return n;
    },
    /** Screen position (CSS px, relative to the map) of site i in the current view. */
    sitePosition(i) {
      const m = map.model;
      const [s, ox, oy] = map.tx();
      return [m.wx[i] * s + ox, m.wy[i] * s + oy];
    },
  };

  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", start);
  else start();
})();
