# SPAR image: the package, its CLI and the shipped novice checkpoint.
#   docker build -f docker/Dockerfile -t spar .
#   docker run --rm -v "$PWD/runs:/app/runs" spar sim --preset medium --seed 0 --out runs/demo
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 \
    SPAR_DATA_DIR=/data

# ffmpeg comes bundled with imageio-ffmpeg; libgl is not needed by opencv-headless.
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends libgomp1 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app
# torch first and pinned: a plain `torch` requirement would pull a multi-GB CUDA build.
# Set TORCH_INDEX to a CPU-wheel index when building outside the project machines.
ARG TORCH_INDEX=""
RUN pip install ${TORCH_INDEX:+--index-url "$TORCH_INDEX"} torch==2.13.0

COPY pyproject.toml README.md ./
COPY core core
COPY storage storage
COPY server server
COPY bench bench
RUN pip install .

VOLUME ["/data"]
ENTRYPOINT ["spar"]
CMD ["--help"]
