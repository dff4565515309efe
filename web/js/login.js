// The login page: username + password -> session cookie (set by the server), then on
// to the page asked for (?next=, same-origin paths only) or the role's own page.
import { api, ApiError, homeFor, showError } from "./api.js";

/** Only a path on this site may be a redirect target (no open redirect via ?next=). */
function safeNext(raw) {
  if (!raw || !raw.startsWith("/") || raw.startsWith("//")) return null;
  return raw;
}

const form = document.getElementById("login-form");
const status = document.getElementById("login-status");
const next = safeNext(new URLSearchParams(location.search).get("next"));

form.addEventListener("submit", async (event) => {
  event.preventDefault();
  const data = new FormData(form);
  status.textContent = "logging in…";
  form.querySelector("button").disabled = true;
  try {
    const res = await api("/api/auth/login", {
      method: "POST",
      body: { username: data.get("username"), password: data.get("password") },
    });
    status.textContent = `logged in as ${res.user.username} (${res.user.role})`;
    location.assign(next ?? homeFor(res.user.role));
  } catch (err) {
    status.textContent = "";
    if (err instanceof ApiError && err.status === 401) showError("wrong user name or password", "log in");
    else if (err instanceof ApiError && err.status === 429) showError(err, "too many attempts, wait");
    else showError(err, "log in");
    form.querySelector("button").disabled = false;
    document.getElementById("password").select();
  }
});

// Already logged in? Say so, with a way on; the form stays usable to switch user.
api("/api/auth/me")
  .then((user) => {
    const link = document.createElement("a");
    link.href = next ?? homeFor(user.role);
    link.textContent = `continue as ${user.username} (${user.role})`;
    status.textContent = "already logged in: ";
    status.append(link);
  })
  .catch(() => {});
