#!/usr/bin/env bash
# Validates the cluster examples as their tools would read them, outside CI:
# the Kubernetes Job against the API's schema (kubernetes-validate, strict:
# unknown fields fail), the Slurm script with bash -n and shellcheck, and
# the image's scripts with shellcheck.
#   tools/deploy_check.sh [PYTHON]   PYTHON: one with kubernetes-validate
#                                    (default /opt/odah-deploy/bin/python)
set -euo pipefail
cd "$(dirname "$0")/.."
py=${1:-/opt/odah-deploy/bin/python}
"$py" -m kubernetes_validate --version >/dev/null 2>&1 \
    || { echo "deploy_check: $py lacks kubernetes-validate (python3 -m venv /opt/odah-deploy && /opt/odah-deploy/bin/pip install kubernetes-validate)" >&2; exit 2; }
command -v shellcheck >/dev/null || { echo "deploy_check: apt-get install shellcheck" >&2; exit 2; }
for k in 1.30.0 1.37.0; do
    "$py" -m kubernetes_validate --strict -k "$k" docs/deploy/k8s-indexed-job.yaml
done
bash -n docs/deploy/slurm-array.sh
shellcheck docs/deploy/slurm-array.sh scripts/device-check tools/container-bases.sh
echo "PASS"
