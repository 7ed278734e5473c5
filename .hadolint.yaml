# hadolint settings for the Dockerfile (tests/packaging/test_packaging.py runs hadolint with them).
# Every finding fails, down to info level; no rule is ignored. A rule that must be
# ignored one day goes under `ignored:` with a comment that says why.
failure-threshold: info
ignored: []
