// The multi-discrete action space as the pages show it. Mirrors core/actions.py:
// branch order vertical, yaw, longitudinal, lateral; index 0 = up / left / forward /
// left, 1 = hold (no-op), 2 = down / right / back / right.

export const BRANCHES = ["vertical", "yaw", "longitudinal", "lateral"];
export const BRANCH_LABELS = ["vertical", "yaw", "longit.", "lateral"];
export const CHOICE_NAMES = [
  ["up", "hold", "down"],
  ["left", "hold", "right"],
  ["forward", "hold", "back"],
  ["left", "hold", "right"],
];
export const NOOP = [1, 1, 1, 1];

// The authors' HITL keys: for each key, the branch it moves and the index it picks.
export const OVERRIDE_KEYS = {
  w: [0, 0], s: [0, 2],
  a: [1, 0], d: [1, 2],
  i: [2, 0], k: [2, 2],
  j: [3, 0], l: [3, 2],
};

/** The key that picks `choice` on `branch` (hold has no key), e.g. keyFor(1, 2) = "d". */
export function keyFor(branch, choice) {
  for (const [key, [b, c]] of Object.entries(OVERRIDE_KEYS)) if (b === branch && c === choice) return key;
  return "";
}

/** "yaw right, longitudinal forward", or "hold" for the no-op (as core/actions.describe_action). */
export function describeAction(action) {
  if (!Array.isArray(action) || action.length !== 4) return "—";
  const parts = action
    .map((v, i) => (v === 1 ? null : `${BRANCHES[i]} ${CHOICE_NAMES[i][v] ?? "?"}`))
    .filter(Boolean);
  return parts.length ? parts.join(", ") : "hold";
}

/** Whether two actions are the same four indices. */
export function sameAction(a, b) {
  return Array.isArray(a) && Array.isArray(b) && a.length === 4 && a.every((v, i) => v === b[i]);
}
