# An S3-compatible server for the container tests: moto's server (PyPI), on the Debian base
# with python3 that deploy/test/build-image.sh makes. The build context holds `moto/`, the
# packages as `pip install --target` left them.
ARG BASE=uop-farm-base-python:bookworm
FROM ${BASE}
COPY moto /opt/moto
ENV PYTHONPATH=/opt/moto PYTHONDONTWRITEBYTECODE=1
USER 10001:10001
EXPOSE 5000
ENTRYPOINT ["python3", "-m", "moto.server", "-H", "0.0.0.0", "-p", "5000"]
