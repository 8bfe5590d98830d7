// Writes the official JSON schemas of the installed @foxglove/schemas package, one file per message
// type (jsonschema/SceneUpdate.json, ...), plus jsonschema/VERSION, for tools/tests/foxglove_schemas.rs.
// The package ships them as a JavaScript module (@foxglove/schemas/jsonschema), not as .json files.
"use strict";
const fs = require("fs");
const path = require("path");

const pinned = require("./package.json").dependencies["@foxglove/schemas"];
const version = require("@foxglove/schemas/package.json").version;
if (version !== pinned) {
  console.error(`@foxglove/schemas ${version} is installed, ${pinned} is pinned: run npm ci here`);
  process.exit(1);
}
const schemas = require("@foxglove/schemas/jsonschema");

const out = path.join(__dirname, "jsonschema");
fs.rmSync(out, { recursive: true, force: true });
fs.mkdirSync(out);
let n = 0;
for (const [name, schema] of Object.entries(schemas)) {
  fs.writeFileSync(path.join(out, `${name}.json`), JSON.stringify(schema, null, 2) + "\n");
  n += 1;
}
fs.writeFileSync(path.join(out, "VERSION"), version + "\n");
console.log(`${n} JSON schemas of @foxglove/schemas ${version} in ${out}`);
