// The console's one way to talk to the REST API (server/API.md) and the one way to
// show an error. Requests ride on the session cookie; state-changing ones carry the
// X-CSRF-Token header copied from the `spar_csrf` cookie, as the server demands.

const UNSAFE = new Set(["POST", "PUT", "PATCH", "DELETE"]);

/** A non-2xx answer, with the server's reason. */
export class ApiError extends Error {
  constructor(status, detail, path) {
    super(`${status}: ${detail}`);
    this.status = status;
    this.detail = detail;
    this.path = path;
  }
}

/** The value of a cookie readable by scripts, or "" when absent. */
export function cookie(name) {
  for (const part of document.cookie.split(";")) {
    const [key, ...rest] = part.trim().split("=");
    if (key === name) return decodeURIComponent(rest.join("="));
  }
  return "";
}

/** The server's `detail` as one readable line (422 bodies carry a list of field errors). */
function detailText(body, fallback) {
  if (!body || body.detail === undefined) return fallback;
  const { detail } = body;
  if (typeof detail === "string") return detail;
  if (Array.isArray(detail)) {
    return detail
      .map((e) => {
        const where = Array.isArray(e.loc) ? e.loc.filter((p) => p !== "body").join(".") : "";
        return where ? `${where}: ${e.msg}` : e.msg;
      })
      .join("; ");
  }
  return JSON.stringify(detail);
}

/** Call the API; resolves to the parsed JSON (or null for 204), throws ApiError otherwise. */
export async function api(path, { method = "GET", body, query } = {}) {
  const url = new URL(path, location.origin);
  if (query) {
    for (const [key, value] of Object.entries(query)) {
      if (value !== undefined && value !== null && value !== "") url.searchParams.set(key, value);
    }
  }
  const headers = { Accept: "application/json" };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  if (UNSAFE.has(method)) headers["X-CSRF-Token"] = cookie("spar_csrf");
  let res;
  try {
    res = await fetch(url, {
      method,
      headers,
      credentials: "same-origin",
      body: body === undefined ? undefined : JSON.stringify(body),
    });
  } catch (err) {
    throw new ApiError(0, `server unreachable (${err.message})`, path);
  }
  const text = await res.text();
  let parsed = null;
  if (text) {
    try {
      parsed = JSON.parse(text);
    } catch {
      parsed = null;
    }
  }
  if (!res.ok) throw new ApiError(res.status, detailText(parsed, res.statusText || "error"), path);
  return parsed;
}

let hideTimer = null;

/** Show an error in the page's one error bar (role=alert, so screen readers speak it). */
export function showError(err, context = "") {
  let bar = document.getElementById("error-bar");
  if (!bar) {
    bar = document.createElement("div");
    bar.id = "error-bar";
    bar.setAttribute("role", "alert");
    bar.innerHTML = '<span class="msg"></span><button type="button" aria-label="dismiss">close</button>';
    bar.querySelector("button").addEventListener("click", () => (bar.hidden = true));
    document.body.append(bar);
  }
  const status = err instanceof ApiError && err.status ? `${err.status} ` : "";
  const what = err instanceof Error ? (err.detail ?? err.message) : String(err);
  const msg = bar.querySelector(".msg");
  msg.textContent = "";
  const strong = document.createElement("strong");
  strong.textContent = `${context ? `${context}: ` : ""}${status}`;
  msg.append(strong, document.createTextNode(what));
  bar.hidden = false;
  clearTimeout(hideTimer);
  hideTimer = setTimeout(() => (bar.hidden = true), 8000);
}

/** The login page's URL that comes back here afterwards. */
export function loginUrl() {
  return `/?next=${encodeURIComponent(location.pathname + location.search)}`;
}

/** The current user, or a redirect to the login page when the session is missing. */
export async function currentUser() {
  try {
    return await api("/api/auth/me");
  } catch (err) {
    if (err instanceof ApiError && err.status === 401) {
      location.replace(loginUrl());
      return new Promise(() => {}); // the page is leaving; nothing after this should run
    }
    throw err;
  }
}

const PAGES = [
  { href: "/overseer.html", label: "Overseer", roles: ["overseer", "admin"] },
  { href: "/annotator.html", label: "Annotator", roles: ["annotator", "admin", "overseer"] },
  { href: "/admin.html", label: "Admin", roles: ["admin"] },
];

/** The page a role lands on after logging in. */
export function homeFor(role) {
  return { overseer: "/overseer.html", annotator: "/annotator.html", admin: "/admin.html" }[role] ?? "/";
}

/** Fill the top bar's nav (pages the role may open, who is logged in, log out). */
export function renderNav(nav, user) {
  nav.textContent = "";
  for (const page of PAGES) {
    if (!page.roles.includes(user.role)) continue;
    const a = document.createElement("a");
    a.href = page.href;
    a.textContent = page.label;
    if (location.pathname === page.href) a.setAttribute("aria-current", "page");
    nav.append(a);
  }
  const who = document.createElement("span");
  who.className = "muted";
  who.dataset.testid = "who";
  who.textContent = user.username;
  who.title = `logged in as ${user.username} (${user.role})`;
  const out = document.createElement("button");
  out.type = "button";
  out.textContent = "log out";
  out.addEventListener("click", async () => {
    try {
      await api("/api/auth/logout", { method: "POST" });
    } catch (err) {
      if (!(err instanceof ApiError && err.status === 401)) showError(err, "log out");
    }
    location.assign("/");
  });
  nav.append(who, out);
}

/**
 * The logged-in user if their role may use this page; otherwise the page body is
 * replaced by a refusal that says which roles may (the server refuses them anyway).
 */
export async function requireRole(roles, pageName) {
  const user = await currentUser();
  const nav = document.querySelector(".topbar nav");
  if (nav) renderNav(nav, user);
  if (roles.includes(user.role)) return user;
  const main = document.querySelector("main");
  main.textContent = "";
  const box = document.createElement("section");
  box.className = "refused";
  box.setAttribute("role", "alert");
  box.dataset.testid = "refused";
  const h = document.createElement("h1");
  h.textContent = `Not for ${user.role}s`;
  const p = document.createElement("p");
  p.textContent = `The ${pageName} page is for ${roles.join(" or ")}. You are logged in as ${user.username} (${user.role}).`;
  const a = document.createElement("a");
  a.href = homeFor(user.role);
  a.textContent = "Go to your page";
  box.append(h, p, a);
  main.append(box);
  return null;
}

/** A compact local time for tables ("2026-12-15 12:04:05"). */
/** Where a sortie flies: its imported site, or the simulated river's preset and seed. */
export function sortiePlace(s) {
  return s.site ? `at ${s.site}` : `${s.preset}/${s.river_seed}`;
}

export function formatTime(iso) {
  if (!iso) return "";
  const d = new Date(iso);
  if (Number.isNaN(d.getTime())) return String(iso);
  const pad = (n) => String(n).padStart(2, "0");
  return `${d.getFullYear()}-${pad(d.getMonth() + 1)}-${pad(d.getDate())} ${pad(d.getHours())}:${pad(d.getMinutes())}:${pad(d.getSeconds())}`;
}

/** Create an element with attributes and children in one call (keeps pages short). */
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs)) {
    if (value === undefined || value === null || value === false) continue;
    if (key === "class") node.className = value;
    else if (key === "text") node.textContent = value;
    else if (key.startsWith("on")) node.addEventListener(key.slice(2), value);
    else if (key === "dataset") Object.assign(node.dataset, value);
    else node.setAttribute(key, value === true ? "" : value);
  }
  for (const child of children.flat()) {
    if (child === null || child === undefined || child === false) continue;
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return node;
}
