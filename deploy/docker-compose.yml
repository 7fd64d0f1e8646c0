# A master and N workers on one Docker engine, no registry needed:
#
#   deploy/build-images.sh                      # tolman-{master,worker}:local
#   head -c 32 /dev/urandom | od -An -tx1 | tr -d ' \n' > deploy/worker-token
#   chmod 0644 deploy/worker-token              # the containers run as 65532
#   docker-compose -f deploy/docker-compose.yml up --scale worker=4
#
# The master finds every worker through the one service name `worker`, which
# the engine's DNS resolves to one address per replica (re-resolved by the
# master, so replicas may come and go). Workers bind all interfaces of the
# private network WITH the shared token; nothing is published on the host.
# Results land on the `results` volume:
#
#   docker-compose -f deploy/docker-compose.yml run --rm --entrypoint /usr/local/bin/master \
#     master report /results           # or: docker cp <master container>:/results .
#
# Knobs (environment, or a `.env` file beside this one): TOLMAN_PRESET,
# TOLMAN_BUDGET, TOLMAN_RUNS, TOLMAN_SEED, TOLMAN_TOKEN_FILE.
#
# Replicas on one machine share its cores: each worker sizes its pool from
# the CPUs it may use (a cgroup quota counts), so give the worker service a
# limit (`cpus: <cores / replicas>` under `worker`); with none, every
# replica starts one thread per core of the machine, and cheap evaluations
# lose up to half their throughput to oversubscription (README, "The
# cluster").

services:
  worker:
    image: tolman-worker:local
    command:
      - --listen
      - 0.0.0.0:50051
      - --token-file
      - /run/secrets/worker_token
    secrets:
      - worker_token
    networks:
      - cluster
    restart: unless-stopped
    healthcheck:
      test:
        - CMD
        - /usr/local/bin/worker-health
        - --addr
        - 127.0.0.1:50051
        - --token-file
        - /run/secrets/worker_token
      interval: 5s
      timeout: 3s
      retries: 3
      start_period: 5s

  master:
    image: tolman-master:local
    command:
      - run
      - --preset
      - ${TOLMAN_PRESET:-esn-fi-vickrey}
      - --budget
      - ${TOLMAN_BUDGET:-200000}
      - --runs
      - ${TOLMAN_RUNS:-1}
      - --seed
      - ${TOLMAN_SEED:-1}
      - --out
      - /results
      - --workers
      - worker:50051
      - --token-file
      - /run/secrets/worker_token
    secrets:
      - worker_token
    volumes:
      - results:/results
    networks:
      - cluster
    depends_on:
      worker:
        condition: service_healthy

secrets:
  worker_token:
    file: ${TOLMAN_TOKEN_FILE:-./worker-token}

volumes:
  results: {}

networks:
  cluster:
    internal: true
