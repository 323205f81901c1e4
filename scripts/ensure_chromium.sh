#!/usr/bin/env bash
# Debian's chromium for the headless-browser tests. Playwright drives it and never
# downloads a browser of its own (that would fail on a machine without internet).
set -u
command -v chromium >/dev/null 2>&1 && exit 0
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "installing Debian's chromium for the browser tests..."
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null \
    || echo "note: apt-get could not install chromium; the browser tests will be skipped" >&2
else
  echo "note: chromium is missing and needs root to install (apt-get install chromium);" \
       "the browser tests will be skipped" >&2
fi
exit 0
