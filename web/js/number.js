// Strict number parsing for every input of the page (settings, plot y ranges): a number literal
// as JSON and the API write it, no thousands separators, no decimal comma, no trailing text
// ("1,5" and "12abc" are refused, not read as 15 or 1 and 12).

const NUMBER = /^[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?$/;

// {value} or {error: why, in words}.
export function parseNumber(text) {
  const s = String(text).trim();
  if (s === "") return { error: "a number is needed" };
  if (!NUMBER.test(s)) {
    const hint = /^[+-]?\d*,\d+$/.test(s) ? " (use a point for decimals: " + s.replace(",", ".") + ")" : "";
    return { error: `"${s}" is not a number${hint}` };
  }
  const v = Number(s);
  if (!Number.isFinite(v)) return { error: `"${s}" is not a finite number` };
  return { value: v };
}
