# The multi-host test's cluster (tests/cluster/run.sh). Every host has its own filesystem: the
# dataset goes to the object store, never to a shared folder.
version: "3.7"
x-aws: &aws
  AWS_ACCESS_KEY_ID: testing
  AWS_SECRET_ACCESS_KEY: testing-secret-never-printed
  AWS_REGION: us-east-1
  AWS_ENDPOINT: http://s3:5000
  AWS_ALLOW_HTTP: "true"
  LODESTAR_LOG: info
services:
  s3:
    image: lodestar-cluster:test
    command: ["s3"]
    hostname: s3
    ports: ["127.0.0.1::5000"]
  ctl:
    image: lodestar-cluster:test
    command: ["slurmctld"]
    hostname: ctl
    environment: *aws
  node1:
    image: lodestar-cluster:test
    command: ["slurmd"]
    hostname: node1
    environment: *aws
  node2:
    image: lodestar-cluster:test
    command: ["slurmd"]
    hostname: node2
    environment: *aws
