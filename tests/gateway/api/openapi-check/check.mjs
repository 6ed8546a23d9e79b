// Validates an OpenAPI document against the official 3.1 schema and resolves every $ref (ctest openapi_valid).
import { Validator } from "@seriousme/openapi-schema-validator";

const file = process.argv[2];
if (!file) {
  console.error("usage: node check.mjs <openapi.json>");
  process.exit(2);
}
const validator = new Validator();
const res = await validator.validate(file);
if (!res.valid) {
  console.error(`${file} does not match the OpenAPI schema:`);
  console.error(JSON.stringify(res.errors, null, 2));
  process.exit(1);
}
if (validator.version !== "3.1") {
  console.error(`${file} is OpenAPI ${validator.version}, expected 3.1`);
  process.exit(1);
}
// Schema validity says nothing about dangling references; resolving them does.
try {
  validator.resolveRefs();
} catch (e) {
  console.error(`${file}: unresolvable $ref: ${e.message}`);
  process.exit(1);
}
console.log(`${file}: valid OpenAPI ${validator.version}`);
