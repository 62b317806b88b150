# STC Capture: one image for the API (`stc serve`), the Dask scheduler and the Dask workers.
# Build from the repository root:  docker build -f docker/Dockerfile -t stc-capture .
FROM python:3.11-slim

# System libraries the wheels load at import time (the same ones scripts/setup.sh installs):
#   libusb-1.0-0  open3d and pyusb          libgomp1  OpenMP of open3d / OpenCV
#   libgl1, libegl1, libudev1                open3d's libOpen3D.so links them (see `ldd`)
RUN apt-get update \
    && apt-get install -y --no-install-recommends libusb-1.0-0 libgomp1 libgl1 libegl1 libudev1 \
    && rm -rf /var/lib/apt/lists/*

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# Extras to install: "cameras" (pylon, GenICam SDKs) for a capture host; build with
# --build-arg STC_EXTRAS= for a processing-only worker image without them.
ARG STC_EXTRAS=cameras

WORKDIR /app
COPY pyproject.toml README.md constraints.txt ./
COPY drivers ./drivers
COPY stc_service ./stc_service
COPY rig_config ./rig_config
RUN pip install -c constraints.txt ".[${STC_EXTRAS}]" && useradd --create-home --uid 1000 stc && mkdir /data && chown stc /data

# Rig YAMLs are not part of the installed package: point the service at the copied ones.
ENV STC_DATA_DIR=/data \
    STC_RIG=/app/rig_config/sim-50.yaml
VOLUME /data
USER stc
EXPOSE 8000
CMD ["stc", "serve", "--host", "0.0.0.0", "--port", "8000"]
