# hilctl on Debian with Python 3.11, installed exactly as the README does; runs the default deployment.
FROM python:3.11-slim-bookworm

WORKDIR /opt/hilctl
COPY . .
RUN python3 -m venv .venv && .venv/bin/pip install -q -e '.[test]'
ENV PATH="/opt/hilctl/.venv/bin:${PATH}" \
    MPLBACKEND=Agg
# logs/ is where runs land; mount it to keep them: docker run -v "$PWD/logs:/opt/hilctl/logs" hilctl
VOLUME ["/opt/hilctl/logs"]
ENTRYPOINT ["hilctl"]
CMD ["run"]
