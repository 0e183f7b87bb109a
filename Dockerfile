# The one image of the SRRL services (SPEC §4); compose.yaml picks the program of each container.
#
#   docker build -t srrl:latest .
#   docker build -t srrl:gpu --build-arg TORCH_INDEX_URL=<PyTorch's CUDA wheel index> .
#
# torch==2.13.0 is pinned in pyproject.toml. A GPU image must install the CUDA build of torch
# 2.13.0 *first*: pass TORCH_INDEX_URL = PyTorch's wheel index for the host's CUDA version (the
# cuXYZ index that ships 2.13.0); `pip install .` then finds 2.13.0+cuXYZ, which satisfies the pin,
# and keeps it. The same argument with PyTorch's CPU index gives a smaller CPU image (plain PyPI's
# Linux torch wheel pulls in the CUDA libraries). Left empty, torch comes from the default index.
FROM python:3.11-slim

ARG TORCH_INDEX_URL=""

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

RUN groupadd --system --gid 1000 srrl \
 && useradd --system --uid 1000 --gid srrl --home-dir /app --shell /usr/sbin/nologin srrl

# `compile: true` (the captured update) builds code at run time: C++ on a CPU, Triton's launcher
# on a GPU. Both need a C/C++ compiler, which python:3.11-slim does not have.
RUN apt-get update \
 && apt-get install -y --no-install-recommends g++ \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /src
RUN if [ -n "$TORCH_INDEX_URL" ]; then pip install --index-url "$TORCH_INDEX_URL" torch==2.13.0; fi

# Dependencies first, in their own layer (torch is GBs): a change of code does not reinstall them.
COPY pyproject.toml README.md ./
RUN mkdir shared services && touch shared/__init__.py services/__init__.py \
 && pip install . \
 && pip uninstall -y srrl

# The project itself, installed into site-packages; the source tree is not kept.
COPY shared ./shared
COPY services ./services
RUN pip install --no-deps . \
 && rm -rf /src \
 && mkdir -p /app/runs \
 && chown -R srrl:srrl /app

WORKDIR /app
USER srrl
EXPOSE 8080
CMD ["srrl", "--help"]
