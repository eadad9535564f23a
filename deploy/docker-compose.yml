# socioform's lab as containers: a Zenoh router, sim-world (standing in for the
# robots), virtual-center and one agent per robot, each in its own container of the
# image deploy/build-image.sh makes. Every process is a Zenoh client of the router
# (tcp/router:7447, deploy/compose/client.json5), multicast scouting off.
#
#   deploy/build-image.sh
#   docker-compose -f deploy/docker-compose.yml up        (or `docker compose …`)
#
# runs the paper scenario to its end and leaves report.json, trajectories.csv,
# trajectories.png, timeseries.png and recording.mcap in $SOCIOFORM_OUT (default
# out/compose of the repository).
# Vision localization (vlm-server): add -f deploy/docker-compose.vision.yml.
#
# Settings (environment or deploy/.env):
#   SOCIOFORM_IMAGE, SOCIOFORM_TAG   the image (socioform:latest)
#   SOCIOFORM_SCENARIO               a file of deploy/scenarios with robots 1-4 (paper-fig10.toml)
#   SOCIOFORM_TIME_SCALE             simulated seconds per wall second (1)
#   SOCIOFORM_OUT                    the run's output directory on the host (../out/compose)
#   SOCIOFORM_USER                   uid:gid that writes it (0:0)
#   SOCIOFORM_NAMESPACE              the key namespace (socioform)
#   SOCIOFORM_ROUTER_PORT            the router's port on the host's 127.0.0.1 (7447)
#   RUST_LOG                         log filter (info)
#
# The file format 2.4 is understood by docker-compose 1.27+ and by `docker compose`.
version: "2.4"

x-process: &process
  image: ${SOCIOFORM_IMAGE:-socioform}:${SOCIOFORM_TAG:-latest}
  networks: [lab]
  volumes:
    - ./compose:/etc/socioform:ro
    - ./scenarios:/scenarios:ro
  environment:
    RUST_LOG: ${RUST_LOG:-info}
    NO_COLOR: "1"
  # A robot computer's process comes back after a crash or a reboot of the engine.
  restart: unless-stopped
  stop_grace_period: 10s

# Health checks: the image has no shell; socioform-probe asks the router whether the
# process's liveliness token is there.
x-health: &health
  interval: 2s
  timeout: 8s
  retries: 3
  start_period: 20s

services:
  router:
    <<: *process
    command:
      - socioform-router
      - --config
      - /etc/socioform/router.json5
      - --namespace
      - ${SOCIOFORM_NAMESPACE:-socioform}
    ports:
      # Watch the lab from the host with any Zenoh client (connect to tcp/127.0.0.1:7447).
      - 127.0.0.1:${SOCIOFORM_ROUTER_PORT:-7447}:7447
    healthcheck:
      <<: *health
      test: [CMD, socioform-probe, --config, /etc/socioform/client.json5, --namespace, "${SOCIOFORM_NAMESPACE:-socioform}", alive, router/0]

  virtual-center:
    <<: *process
    command: [virtual-center, --scenario, "/scenarios/${SOCIOFORM_SCENARIO:-paper-fig10.toml}", --config, /etc/socioform/client.json5, --namespace, "${SOCIOFORM_NAMESPACE:-socioform}"]
    depends_on:
      router: { condition: service_healthy }
    healthcheck:
      <<: *health
      test: [CMD, socioform-probe, --config, /etc/socioform/client.json5, --namespace, "${SOCIOFORM_NAMESPACE:-socioform}", alive, virtual-center/0]

  agent-1:
    <<: *process
    command: [agent, --scenario, "/scenarios/${SOCIOFORM_SCENARIO:-paper-fig10.toml}", --id, "1", --config, /etc/socioform/client.json5, --namespace, "${SOCIOFORM_NAMESPACE:-socioform}"]
    depends_on:
      router: { condition: service_healthy }
    healthcheck:
      <<: *health
      test: [CMD, socioform-probe, --config, /etc/socioform/client.json5, --namespace, "${SOCIOFORM_NAMESPACE:-socioform}", alive, agent/1]

  agent-2:
    <<: *process
    command: [agent, --scenario, "/scenarios/${SOCIOFORM_SCENARIO:-paper-fig10.toml}", --id, "2", --config, /etc/socioform/client.json5, --namespace, "${SOCIOFORM_NAMESPACE:-socioform}"]
    depends_on:
      router: { condition: service_healthy }
    healthcheck:
      <<: *health
      test: [CMD, socioform-probe, --config, /etc/socioform/client.json5, --namespace, "${SOCIOFORM_NAMESPACE:-socioform}", alive, agent/2]

  agent-3:
    <<: *process
    command: [agent, --scenario, "/scenarios/${SOCIOFORM_SCENARIO:-paper-fig10.toml}", --id, "3", --config, /etc/socioform/client.json5, --namespace, "${SOCIOFORM_NAMESPACE:-socioform}"]
    depends_on:
      router: { condition: service_healthy }
    healthcheck:
      <<: *health
      test: [CMD, socioform-probe, --config, /etc/socioform/client.json5, --namespace, "${SOCIOFORM_NAMESPACE:-socioform}", alive, agent/3]

  agent-4:
    <<: *process
    command: [agent, --scenario, "/scenarios/${SOCIOFORM_SCENARIO:-paper-fig10.toml}", --id, "4", --config, /etc/socioform/client.json5, --namespace, "${SOCIOFORM_NAMESPACE:-socioform}"]
    depends_on:
      router: { condition: service_healthy }
    healthcheck:
      <<: *health
      test: [CMD, socioform-probe, --config, /etc/socioform/client.json5, --namespace, "${SOCIOFORM_NAMESPACE:-socioform}", alive, agent/4]

  # The run: it starts once every process above is healthy, waits until every agent
  # has its reference and its pose, runs the scenario to its end, writes its outputs
  # to the mounted directory and exits. It is not restarted: one `up`, one run.
  sim-world:
    <<: *process
    command:
      - sim-world
      - run
      - --scenario
      - /scenarios/${SOCIOFORM_SCENARIO:-paper-fig10.toml}
      - --out
      - /out
      - --live
      - --time-scale
      - "${SOCIOFORM_TIME_SCALE:-1}"
      - --localization
      - truth
      - --wait-for-lab
      - "120"
      - --config
      - /etc/socioform/client.json5
      - --namespace
      - ${SOCIOFORM_NAMESPACE:-socioform}
    user: ${SOCIOFORM_USER:-0:0}
    volumes:
      - ./compose:/etc/socioform:ro
      - ./scenarios:/scenarios:ro
      - ${SOCIOFORM_OUT:-../out/compose}:/out
    restart: "no"
    depends_on:
      router: { condition: service_healthy }
      virtual-center: { condition: service_healthy }
      agent-1: { condition: service_healthy }
      agent-2: { condition: service_healthy }
      agent-3: { condition: service_healthy }
      agent-4: { condition: service_healthy }
    healthcheck:
      <<: *health
      test: [CMD, socioform-probe, --config, /etc/socioform/client.json5, --namespace, "${SOCIOFORM_NAMESPACE:-socioform}", alive, sim-world/0]

networks:
  # The lab's own network: its processes reach each other by service name.
  lab:
    driver: bridge
