#!/bin/sh
# Install the Khronos glTF Validator (npm package gltf-validator) under .cache/node, where
# tests/gltf_validate.js finds it. Needs node and npm; the package is pure JavaScript.
set -eu
VERSION="2.0.0-dev.3.10"
REPO="$(cd "$(dirname "$0")/.." && pwd)"
PREFIX="$REPO/.cache/node"
mkdir -p "$PREFIX"
npm install --prefix "$PREFIX" --no-audit --no-fund --fetch-retries=0 --fetch-timeout=15000 "gltf-validator@$VERSION"
node -e "console.log('gltf-validator', require('$PREFIX/node_modules/gltf-validator').version())"
