# IAGF-SA server image:  docker build -t iagf-sa . && docker run -p 8080:8080 iagf-sa
# then open http://localhost:8080.
#
# The image installs and starts the product with the very Makefile targets of the README's
# Quick start (`make install`, `make run`), so what CI proves with `make test` covers it;
# tests/test_packaging.py keeps the two in step.
FROM python:3.11-slim

RUN apt-get update \
 && apt-get install -y --no-install-recommends make \
 && rm -rf /var/lib/apt/lists/*

RUN useradd --create-home --uid 1000 iagf
WORKDIR /home/iagf/app
COPY --chown=iagf:iagf . .
USER iagf

# `make install` installs the runtime only (no torch: serving never imports it).
ENV PYTHON=python3.11 \
    PYTHONUNBUFFERED=1
RUN make install

EXPOSE 8080
HEALTHCHECK --interval=30s --timeout=5s --start-period=90s --retries=3 \
  CMD [".venv/bin/python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8080/healthz', timeout=4).status == 200 else 1)"]

CMD ["make", "run", "HOST=0.0.0.0", "PORT=8080"]
