# The binaries `cargo test` builds, for the scripts that run them directly (source this file,
# then `binaries`): HAUSR_BIN (the `hausr` bin target), INTEGRATION_BIN, TRAINING_BIN,
# GOLDEN_BIN and ENCODER_BIN (the test binaries of tests/integration/, tests/training/,
# tests/golden.rs and tests/encoder.rs), in
# the profile CARGO_TEST_FLAGS says (`--release` in `make test`); any already set is kept.
# Building them is `cargo test --no-run`, which builds nothing when `cargo test` just ran.
# Running a test binary directly, rather than through `cargo test`, leaves cargo's lock on the
# build directory free, so suites can run side by side (tests/suites.sh).

binaries() {
  local py=${VENV:-.venv}/bin/python found
  [ -x "$py" ] || py=python3
  if [ -n "${HAUSR_BIN:-}" ] && [ -n "${INTEGRATION_BIN:-}" ] && [ -n "${TRAINING_BIN:-}" ] \
    && [ -n "${GOLDEN_BIN:-}" ] && [ -n "${ENCODER_BIN:-}" ]; then
    return 0
  fi
  found=$(cargo test ${CARGO_TEST_FLAGS:-} --no-run --quiet --message-format=json-render-diagnostics | "$py" -c '
import json, sys
names = {("bin", "hausr"): "HAUSR_BIN", ("test", "integration"): "INTEGRATION_BIN",
         ("test", "training"): "TRAINING_BIN", ("test", "golden"): "GOLDEN_BIN",
         ("test", "encoder"): "ENCODER_BIN"}
for line in sys.stdin:
    message = json.loads(line)
    target = message.get("target", {})
    if message.get("reason") != "compiler-artifact" or not message.get("executable"):
        continue
    for kind in target.get("kind", []):
        # The bin target itself, not the unit-test harness built from it.
        if kind == "bin" and message.get("profile", {}).get("test"):
            continue
        name = names.get((kind, target.get("name")))
        if name:
            print(name + "=" + message["executable"])
') || { echo "cargo test --no-run failed" >&2; return 1; }
  local line
  while IFS= read -r line; do
    local name=${line%%=*}
    [ -n "${!name:-}" ] || export "$line"
  done <<<"$found"
  local name
  for name in HAUSR_BIN INTEGRATION_BIN TRAINING_BIN GOLDEN_BIN ENCODER_BIN; do
    [ -x "${!name:-}" ] || { echo "no $name (got '${!name:-}')" >&2; return 1; }
  done
}
