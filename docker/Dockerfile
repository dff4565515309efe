# SPAR image: the console server, the retrain worker and the CLI, with the shipped novice.
#   docker build -f docker/Dockerfile -t spar .
#   docker run --rm -v "$PWD/runs:/app/runs" spar sim --preset medium --seed 0 --out runs/demo
# The compose file beside this one runs it as server + worker on PostgreSQL.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 \
    SPAR_DATA_DIR=/data

# ffmpeg comes bundled with imageio-ffmpeg; libgl is not needed by opencv-headless.
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends libgomp1 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app
# Every package from requirements.lock, hash-checked, nothing resolved at build time.
# The lock pins the CPU build of torch (2.13.0+cpu), which PyPI does not carry: on the
# project machines pip finds it on disk, elsewhere TORCH_INDEX supplies it.
ARG TORCH_INDEX="https://download.pytorch.org/whl/cpu"
COPY requirements.lock ./
RUN pip install --require-hashes --no-deps ${TORCH_INDEX:+--extra-index-url "$TORCH_INDEX"} \
        -r requirements.lock

COPY pyproject.toml README.md ./
COPY core core
COPY storage storage
COPY server server
COPY bench bench
COPY web web
# Editable, so that the server finds the console pages in /app/web beside its package;
# no deps and no build isolation: the lock already installed them and the build backend.
RUN pip install --no-deps --no-build-isolation -e . \
    && useradd --create-home --uid 10001 spar \
    && mkdir -p /data && chown spar:spar /data

USER spar
VOLUME ["/data"]
# 8000 console (the 3-D map included, at /map/: viser's own port is loopback only),
# 14540/udp MAVLink from a vehicle (PX4 SITL's default).
EXPOSE 8000 14540/udp
HEALTHCHECK --interval=10s --timeout=3s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=2)"]
ENTRYPOINT ["spar"]
CMD ["--help"]
