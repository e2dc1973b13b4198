// placeholder: filled in by its owner (see harness.mjs)
import { test } from "node:test";
test("placeholder", () => {});
