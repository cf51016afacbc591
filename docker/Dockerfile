# The swarm-guidance package: `swarm-guidance` and `flight-sim` on one image.
#
#   docker build -f docker/Dockerfile -t swarm-guidance .
#
# BASE_IMAGE is any Debian-like image with Python >= 3.11, its venv module and `useradd`; the
# default is the official one. `make docker-check` (docker/check.sh) builds on a Debian bookworm
# base made locally with debootstrap instead:
#
#   docker build --build-arg BASE_IMAGE=localhost/swarm-guidance-base:bookworm ...
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}

# The numba cache and matplotlib's config live in the image, not in a home directory: the law is
# compiled once at build time instead of at every start, and the image runs as any user id.
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 MAVLINK20=1 \
    VIRTUAL_ENV=/opt/venv PATH=/opt/venv/bin:$PATH \
    NUMBA_CACHE_DIR=/var/cache/swarm-guidance/numba \
    MPLCONFIGDIR=/var/cache/swarm-guidance/matplotlib

# The dependencies alone first, read from pyproject.toml, so that this layer is rebuilt only when
# they change, not on every edit of the code. A venv, because Debian's own Python refuses pip
# installs into the system (PEP 668); on the official image it costs nothing.
COPY pyproject.toml /src/
RUN python3 -m venv /opt/venv \
    && python3 -c "import tomllib; print('\n'.join(tomllib.load(open('/src/pyproject.toml', 'rb'))['project']['dependencies']))" \
        > /src/requirements.txt \
    && pip install --no-cache-dir -r /src/requirements.txt

# The packages (with the aircraft files, package data of flight_sim), built from a copy that is
# then removed: /app keeps only what the commands read at run time.
COPY README.md LICENSE /src/
COPY swarm_guidance /src/swarm_guidance
COPY flight_sim /src/flight_sim
COPY mission /src/mission
RUN pip install --no-cache-dir --no-deps /src \
    && rm -rf /src \
    && useradd --uid 1000 --create-home swarm \
    && mkdir -p /app/runs "$NUMBA_CACHE_DIR" "$MPLCONFIGDIR" \
    && chown swarm:swarm /app/runs

WORKDIR /app
COPY scenarios ./scenarios
COPY docs ./docs

# Compile the law serve runs (its warm-up, on a link that nothing answers) and build
# matplotlib's font cache; both caches stay writable for whichever user runs the image.
RUN swarm-guidance serve --connect=udpout:127.0.0.1:9 --mission=scenarios/missions/thesis-2d.plan \
        --scenario=scenarios/thesis/2d-run1.toml --informed=1 --duration=0 --quiet \
    && python3 -c "import matplotlib.pyplot" \
    && chmod -R a+rwX /var/cache/swarm-guidance

USER swarm
ENTRYPOINT ["swarm-guidance"]
CMD ["--help"]
