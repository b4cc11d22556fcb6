# The Minibus image: the package and its configs, entrypoint `minibus`.
#   docker build -f docker/Dockerfile -t minibus .        (from the repository root)
#   docker run --rm --network host minibus up --config config/demo.yaml --sim --steps 20
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app
COPY . /app
# the real speaker (hardware_adapters/real/espeak.py) speaks with Debian's espeak-ng;
# the camera's OpenCV is the vision extra
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends espeak-ng \
    && rm -rf /var/lib/apt/lists/*
RUN pip install '.[vision]' && useradd --create-home --uid 1000 mini && mkdir -p /app/state && chown -R mini /app
USER mini

# config/ is read from the working directory (minibus.config.default_config_path)
ENTRYPOINT ["minibus"]
CMD ["up", "--config", "config/robot.yaml"]
