# A distributed fig2b across containers, secured: a Zenoh router (the official image,
# pinned to the Python package's version) holds every process's password and the run's
# access policy (docs/PROTOCOL.md §6); the world and one process per agent log in to it
# as clients. Multicast does not cross Docker networks, so every config names the router.
#
# Each service mounts only its own file (its password): the router alone sees the
# dictionary and the policy; no process can read another's login.
# Once, on the host (writes ./secrets, mode 0600; the configs name /secrets, the mount):
#   ail acl fig2b --run compose --listen tcp/router:7447 --router --out secrets --mounted-at /secrets
# Then: docker compose up --build ; results land in ./results/compose on the host.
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
    command: ["-c", "/secrets/router.json5"]
    volumes:
      - ./secrets/router.json5:/secrets/router.json5:ro
      - ./secrets/users.txt:/secrets/users.txt:ro
    ports:
      - "7447:7447"

  world:
    <<: *agent
    command: ["world", "fig2b", "--run", "compose", "--seeds", "1", "--games", "60",
              "--out", "/results/compose", "--quiet", "--force",
              "--config", "/secrets/world.json5"]
    volumes:
      - ./results:/results
      - ./secrets/world.json5:/secrets/world.json5:ro

  observer:
    <<: *agent
    command: ["observer", "--run", "compose", "--name", "observer",
              "--config", "/secrets/observer.json5"]
    volumes:
      - ./secrets/observer.json5:/secrets/observer.json5:ro

  mentor:
    <<: *agent
    command: ["mentor", "--run", "compose", "--name", "mentor",
              "--config", "/secrets/mentor.json5"]
    volumes:
      - ./secrets/mentor.json5:/secrets/mentor.json5:ro

  # The shipped market experiment (profile "market": two observers, four mentors m1 .. m4)
  # with a scalable mentor service: ONE process hosts every mentor, each with its own
  # seat, secret and brain (ail mentor --name m --count K hosts m1 .. mK), logged in to
  # the router as the host, whose access rules are its mentors' and no other agent's;
  # the observers share a host the same way. For more mentors, raise --count (and
  # --agents-per-process) with an experiment whose mentors are m1 .. mK. Once, on the host:
  #   ail acl market --run market --listen tcp/router-market:7447 --router --out secrets/market --mounted-at /secrets/market --agents-per-process 4
  # Then: docker compose --profile market up --build ; results in ./results/market.
  router-market:
    image: eclipse/zenoh:1.10.2
    profiles: ["market"]
    command: ["-c", "/secrets/market/router.json5"]
    volumes:
      - ./secrets/market/router.json5:/secrets/market/router.json5:ro
      - ./secrets/market/users.txt:/secrets/market/users.txt:ro

  world-market:
    <<: *agent
    profiles: ["market"]
    depends_on:
      - router-market
    command: ["world", "market", "--run", "market", "--seeds", "1", "--games", "12",
              "--out", "/results/market", "--quiet", "--force",
              "--config", "/secrets/market/world.json5"]
    volumes:
      - ./results:/results
      - ./secrets/market/world.json5:/secrets/market/world.json5:ro

  observers-market:
    <<: *agent
    profiles: ["market"]
    depends_on:
      - router-market
    command: ["observer", "--run", "market", "--name", "o1", "--name", "o2",
              "--config", "/secrets/market/host-observer-1.json5"]
    volumes:
      - ./secrets/market/host-observer-1.json5:/secrets/market/host-observer-1.json5:ro

  mentors-market:
    <<: *agent
    profiles: ["market"]
    depends_on:
      - router-market
    command: ["mentor", "--run", "market", "--name", "m", "--count", "4",
              "--config", "/secrets/market/host-mentor-1.json5"]
    volumes:
      - ./secrets/market/host-mentor-1.json5:/secrets/market/host-mentor-1.json5:ro
