# A distributed fig2b across containers: a Zenoh router (the official image, pinned to
# the Python package's version), the world and one process per agent, all connecting
# to the router (multicast does not cross Docker networks, so every service names it).
# Start: docker compose up --build ; results land in ./results/compose on the host.
version: "3.8"

x-agent: &agent
  build: .
  image: active-imitation:0.1.0
  depends_on:
    - router
  restart: "no"

services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["--no-multicast-scouting", "--listen", "tcp/0.0.0.0:7447"]
    ports:
      - "7447:7447"

  world:
    <<: *agent
    command: ["world", "fig2b", "--run", "compose", "--seeds", "1", "--games", "60",
              "--out", "/results/compose", "--quiet",
              "--mode", "client", "--connect", "tcp/router:7447"]
    volumes:
      - ./results:/results

  observer:
    <<: *agent
    command: ["observer", "--run", "compose", "--name", "observer",
              "--mode", "client", "--connect", "tcp/router:7447"]

  mentor:
    <<: *agent
    command: ["mentor", "--run", "compose", "--name", "mentor",
              "--mode", "client", "--connect", "tcp/router:7447"]
