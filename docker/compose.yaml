# Six JSBSim aircraft and the guidance service flying them, as in `make demo` but in real time.
#
#   docker compose -f docker/compose.yaml up --build
#
# The guidance container shares the simulator's network namespace, so both talk over
# 127.0.0.1 exactly as on one machine (the simulator binds to loopback only). To fly real
# autopilots instead, drop the flight-sim service and point --connect at them (see README).
#
# serve writes its records to ../runs/compose as the image's user, uid 1000, so ../runs must be
# writable by that uid: make it yourself first (`mkdir -p runs`; a folder that Docker makes for
# the mount belongs to root, and serve stops with "Permission denied: 'runs/compose'"), or run
# the guidance service as yourself with `user: "UID:GID"` (the image runs as any user id).
#
# `make docker-check` builds this image and runs these two commands in it with buildah, on
# ports 35760.. instead of 5760.. (docker/check.sh).
name: swarm-guidance

services:
  flight-sim:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    entrypoint: ["flight-sim"]
    command:
      - --count=6
      - --home=-35.363261,149.165230,584
      - --ring-counts=3,3
      - --ring-radii=40,80
      - --ring-phases=0,60
      - --ring-altitudes=100,100
      - --speedup=1
    stop_signal: SIGINT

  guidance:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    network_mode: "service:flight-sim"
    depends_on: [flight-sim]
    volumes:
      - ../runs:/app/runs
    command:
      - serve
      - --mission=scenarios/missions/thesis-2d.plan
      - --scenario=scenarios/thesis/2d-run1.toml
      - --vehicles=1-6
      - --informed=1,5
      - --take-control
      - --min-altitude=30
      - --out=runs/compose
      - --connect=udpout:127.0.0.1:5760
      - --connect=udpout:127.0.0.1:5770
      - --connect=udpout:127.0.0.1:5780
      - --connect=udpout:127.0.0.1:5790
      - --connect=udpout:127.0.0.1:5800
      - --connect=udpout:127.0.0.1:5810
    stop_signal: SIGINT
