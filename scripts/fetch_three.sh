#!/usr/bin/env bash
# Re-fetch the vendored three.js files (src/dynhair/data/three/) from the npm package `three`
# at the pinned version (dynhair.figures.viewer.THREE_VERSION). Needs npm and network.
#   scripts/fetch_three.sh            # the pinned version
#   scripts/fetch_three.sh 0.171.0    # another version: then update THREE_VERSION too
set -euo pipefail
cd "$(dirname "$0")/.."
VERSION=${1:-$(sed -n 's/^THREE_VERSION = "\(.*\)"/\1/p' src/dynhair/figures/viewer.py)}
DEST=src/dynhair/data/three
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
(cd "$TMP" && npm pack --silent "three@$VERSION" >/dev/null && tar xzf "three-$VERSION.tgz")
mkdir -p "$DEST"
cp "$TMP/package/build/three.module.min.js" "$DEST/three.module.min.js"
cp "$TMP/package/examples/jsm/controls/OrbitControls.js" "$DEST/OrbitControls.js"
cp "$TMP/package/LICENSE" "$DEST/LICENSE"
echo "$VERSION" > "$DEST/VERSION"
(cd "$DEST" && sha256sum three.module.min.js OrbitControls.js LICENSE > SHA256SUMS)
echo "three $VERSION -> $DEST"
