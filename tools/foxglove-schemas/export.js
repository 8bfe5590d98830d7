// Writes the official JSON schemas of the installed @foxglove/schemas package, one file per message
// type (jsonschema/SceneUpdate.json, ...), plus jsonschema/VERSION, for tools/tests/foxglove_schemas.rs.
// The package ships them as a JavaScript module (@foxglove/schemas/jsonschema), not as .json files.
//
// `node export.js --embedded DIR` instead rewrites each <Type>.json already in DIR (the schemas the
// recorder embeds, tools/src/pipeline/foxglove_schemas/) as the official schema less its
// documentation (description, $comment), after a version bump; the test checks they match.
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

function withoutDocs(v) {
  if (Array.isArray(v)) return v.map(withoutDocs);
  if (v === null || typeof v !== "object") return v;
  const out = {};
  for (const [k, x] of Object.entries(v)) {
    if (k !== "description" && k !== "$comment") out[k] = withoutDocs(x);
  }
  return out;
}

const i = process.argv.indexOf("--embedded");
if (i >= 0) {
  const dir = path.resolve(process.argv[i + 1]);
  let n = 0;
  for (const file of fs.readdirSync(dir).filter((f) => f.endsWith(".json"))) {
    const name = path.basename(file, ".json");
    if (!(name in schemas)) {
      console.error(`${dir}/${file}: @foxglove/schemas ${version} has no ${name}`);
      process.exit(1);
    }
    fs.writeFileSync(path.join(dir, file), JSON.stringify(withoutDocs(schemas[name]), null, 1) + "\n");
    n += 1;
  }
  console.log(`${n} embedded schemas of @foxglove/schemas ${version} rewritten in ${dir}`);
  process.exit(0);
}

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
