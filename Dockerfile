# One image for both roles: the API (default command) and the onboarding worker
# (`celery -A app.jobs.celery_app worker`). Steps mirror scripts/setup.sh.
FROM python:3.11-slim-bookworm
ENV DEBIAN_FRONTEND=noninteractive PYOPENGL_PLATFORM=osmesa HF_HUB_OFFLINE=1 YOLO_OFFLINE=1 \
    PIP_NO_CACHE_DIR=1 ZEROPOSE_DATA_DIR=/data
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends \
        libosmesa6 libegl1 libgl1 libgomp1 libusb-1.0-0 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /srv/zeropose
COPY pyproject.toml README.md ./
COPY zeropose ./zeropose
COPY app ./app
COPY migrations ./migrations
COPY alembic.ini ./
ARG EXTRAS=""
RUN python -m venv /srv/venv && /srv/venv/bin/pip install -q --upgrade pip \
    && /srv/venv/bin/pip install -q -e ".${EXTRAS:+[$EXTRAS]}" \
    && /srv/venv/bin/python -c "from zeropose.registration import warm_kernels; warm_kernels()"
# (the last step compiles the numba kernels into the image's cache: no compilation at start-up)
ENV PATH=/srv/venv/bin:$PATH
VOLUME /data
EXPOSE 8000
CMD ["zeropose", "serve", "--host", "0.0.0.0", "--port", "8000"]
