# Ray cluster launcher (`ray up scripts/ray-cluster.yaml`) for autorobotist experiments: docs/cluster.md.
# A small head (runs the driver: run stores, cache, LLM calls; no evaluations) and a fixed set of
# CPU workers (min_workers = max_workers: the executor places tasks itself, so it needs the nodes to
# exist rather than an autoscaler reacting to queued tasks).  Adapt provider, region and types.
cluster_name: autorobotist
max_workers: 4
provider:
  type: aws
  region: us-east-1
auth:
  ssh_user: ubuntu
available_node_types:
  head:
    node_config: {InstanceType: m7i.xlarge}
    resources: {CPU: 0}          # a 0-CPU head: evaluations run on the workers only
  worker:
    node_config: {InstanceType: c7i.16xlarge}
    min_workers: 4
    max_workers: 4
    resources: {}                # every vCPU is an evaluation slot (cpus_per_task = 1)
head_node_type: head
file_mounts:
  /opt/wheels: ./.cache/wheels/cluster   # built once by scripts/cluster_wheels.sh
# The nodes must run exactly the driver's Python (.cache/wheels/cluster/python-version.txt): use an
# image whose python3.11 is that version, or install that version here before the venv is made.
setup_commands:
  - test "$(python3.11 -c 'import platform; print(platform.python_version())')" = "$(cat /opt/wheels/python-version.txt)" || { echo "python3.11 is not $(cat /opt/wheels/python-version.txt)"; exit 1; }
  - sudo apt-get update -qq && sudo apt-get install -y -qq python3.11-venv libgl1 libx11-6
  - sudo python3.11 -m venv /opt/ar && sudo chown -R $USER /opt/ar
  - /opt/ar/bin/pip install -q --extra-index-url https://download.pytorch.org/whl/cpu -r /opt/wheels/requirements.txt
  - /opt/ar/bin/pip install -q --no-deps --force-reinstall /opt/wheels/*.whl
  - /opt/ar/bin/pip install -q "ray[default]==$(/opt/ar/bin/python -c 'import ray; print(ray.__version__)')"
head_start_ray_commands:
  - /opt/ar/bin/ray stop                 # a second `ray up` finds Ray running: stop it first
  - RAY_worker_niceness=0 /opt/ar/bin/ray start --head --port=6379 --num-cpus=0 --dashboard-host=0.0.0.0 --autoscaling-config=~/ray_bootstrap_config.yaml
worker_start_ray_commands:
  - /opt/ar/bin/ray stop
  - RAY_worker_niceness=0 /opt/ar/bin/ray start --address=$RAY_HEAD_IP:6379
