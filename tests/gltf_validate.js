// Validate a .glb or .gltf with the Khronos glTF Validator and print its report as JSON.
// Usage: node tests/gltf_validate.js FILE [VALIDATOR_DIR]
// VALIDATOR_DIR defaults to .cache/node/node_modules/gltf-validator (batch/install_gltf_validator.sh).
"use strict";
const fs = require("fs");
const path = require("path");

const file = path.resolve(process.argv[2]);
const validatorDir = process.argv[3] ||
    path.join(__dirname, "..", ".cache", "node", "node_modules", "gltf-validator");
const validator = require(validatorDir);

function readBeside(uri) {
    return new Promise((resolve, reject) => {
        fs.readFile(path.resolve(path.dirname(file), decodeURIComponent(uri)), (error, data) =>
            error ? reject(error.toString()) : resolve(new Uint8Array(data)));
    });
}

validator.validateBytes(new Uint8Array(fs.readFileSync(file)), {
    uri: path.basename(file),
    maxIssues: 0,
    writeTimestamp: false,
    externalResourceFunction: readBeside,
}).then((report) => {
    process.stdout.write(JSON.stringify(report));
}, (error) => {
    process.stderr.write(String(error) + "\n");
    process.exit(2);
});
