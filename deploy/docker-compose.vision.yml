# Vision localization for the docker-compose lab: adds vlm-server (ArUco markers in
# sim-world's rendered camera frames → robot and obstacle poses) and makes sim-world
# publish camera frames instead of true poses. Use it on top of the main file:
#
#   docker-compose -f deploy/docker-compose.yml -f deploy/docker-compose.vision.yml up
#
# (or SOCIOFORM_LOCALIZATION=vision deploy/compose-test.sh). sim-world's command is
# the main file's with `--localization vision`.
version: "2.4"

services:
  vlm-server:
    image: ${SOCIOFORM_IMAGE:-socioform}:${SOCIOFORM_TAG:-latest}
    networks: [lab]
    volumes:
      - ./compose:/etc/socioform:ro
      - ./scenarios:/scenarios:ro
    environment:
      RUST_LOG: ${RUST_LOG:-info}
    restart: unless-stopped
    stop_grace_period: 10s
    command: [vlm-server, --scenario, "/scenarios/${SOCIOFORM_SCENARIO:-paper-fig10.toml}", --source, zenoh, --config, /etc/socioform/client.json5, --namespace, "${SOCIOFORM_NAMESPACE:-socioform}"]
    depends_on:
      router: { condition: service_healthy }
    healthcheck:
      interval: 2s
      timeout: 8s
      retries: 3
      start_period: 20s
      test: [CMD, socioform-probe, --config, /etc/socioform/client.json5, --namespace, "${SOCIOFORM_NAMESPACE:-socioform}", alive, vlm-server/0]

  sim-world:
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
      - vision
      - --wait-for-lab
      - "120"
      - --config
      - /etc/socioform/client.json5
      - --namespace
      - ${SOCIOFORM_NAMESPACE:-socioform}
    depends_on:
      vlm-server: { condition: service_healthy }
