# One image for every role of a distributed run (world, observers, mentors).
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY mdp mdp
COPY protocol protocol
COPY world_server world_server
COPY observer_agent observer_agent
COPY mentor_agent mentor_agent
COPY agent agent
COPY router router
COPY ail ail
RUN pip install --no-cache-dir '.[plot]'
ENTRYPOINT ["ail"]
