# cocarry as containers: a zenoh router (official image) and the three services built from the
# repository's Dockerfile, each connecting to the router by endpoint. The UI is published on
# 127.0.0.1 only: anyone who reaches its port can lead the robot. Inside its container the UI binds
# every interface so that the published port reaches it, hence its `--insecure`. Every service restarts unless
# stopped, as `cocarry up` restarts its children (compose backs off too, but never gives up); each
# recovers from another's restart on its own (README, "Supervision and recovery").
name: cocarry

x-service: &service
  build:
    context: .
    dockerfile: Dockerfile
  image: cocarry:latest
  restart: unless-stopped
  depends_on:
    - router

services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    restart: unless-stopped

  sim:
    <<: *service
    command: ["sim", "--rig", "default", "--connect", "tcp/router:7447"]

  controller:
    <<: *service
    command: ["controller", "--rig", "default", "--connect", "tcp/router:7447"]
    depends_on:
      - router
      - sim

  ui:
    <<: *service
    command: ["ui", "--rig", "default", "--connect", "tcp/router:7447", "--host", "0.0.0.0", "--insecure", "--port", "8080"]
    ports:
      - "127.0.0.1:8080:8080"
