#!/usr/bin/env bash
# Headless Chromium for the view's browser tests (tests/integration/view/test_browser.py):
# Debian's chromium, installed when it is absent, apt-get is there and we are root (as on CI).
# Quick when it is present. Elsewhere the browser tests say they were skipped and why.
set -euo pipefail
if command -v chromium >/dev/null 2>&1; then
    exit 0
fi
if ! command -v apt-get >/dev/null 2>&1 || [ "$(id -u)" != 0 ]; then
    echo "chromium is not installed and cannot be installed here (needs root and apt-get):" \
         "the view's browser tests will be skipped" >&2
    exit 0
fi
echo "installing Debian's chromium for the view's browser tests ..."
export DEBIAN_FRONTEND=noninteractive
# fonts-liberation: legible text in the page's screenshots; a second try for a mirror's hiccup
for attempt in 1 2; do
    if apt-get update -qq && \
        apt-get install -y -qq --no-install-recommends chromium fonts-liberation >/dev/null; then
        command -v chromium
        exit 0
    fi
    sleep 5
done
echo "could not install chromium: the view's browser tests will be skipped" >&2
