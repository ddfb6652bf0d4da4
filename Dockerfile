# hilctl on Debian with Python 3.11: a built wheel (no editable install, no tests, no .git), run as
# an unprivileged user; the default command runs the default deployment (sim-nominal).
#   docker build -t hilctl . && docker run --rm -v "$PWD/logs:/var/lib/hilctl/logs" hilctl
FROM python:3.11-slim-bookworm AS build

ENV PIP_DISABLE_PIP_VERSION_CHECK=1
RUN python3 -m venv /opt/hilctl
WORKDIR /src

# 1. dependencies only (base + the extras the image ships): rebuilt when pyproject.toml changes
COPY pyproject.toml constraints.txt ./
RUN python3 -c "import tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; \
extra = p['optional-dependencies']; print('\n'.join(p['dependencies'] + extra['sim'] + extra['plot']))" \
        > /tmp/requirements.txt \
    && /opt/hilctl/bin/pip install --no-cache-dir -c constraints.txt -r /tmp/requirements.txt

# 2. the source, built into a wheel and installed without touching the dependencies again
COPY README.md LICENSE ./
COPY hilctl/ hilctl/
COPY drivers/ drivers/
COPY sim/ sim/
COPY configs/ configs/
RUN /opt/hilctl/bin/pip wheel --no-cache-dir --no-deps --wheel-dir /dist . \
    && /opt/hilctl/bin/pip install --no-cache-dir --no-deps /dist/hilctl-*.whl

FROM python:3.11-slim-bookworm

COPY --from=build /opt/hilctl /opt/hilctl
RUN useradd --system --create-home --home-dir /var/lib/hilctl --uid 10001 hilctl \
    && mkdir -p /var/lib/hilctl/logs \
    && chown hilctl:hilctl /var/lib/hilctl/logs
ENV PATH="/opt/hilctl/bin:${PATH}" \
    MPLBACKEND=Agg \
    HILCTL_STATE_DIR=/var/lib/hilctl/state \
    NUMBA_CACHE_DIR=/var/lib/hilctl/.cache/numba
USER 10001
WORKDIR /var/lib/hilctl
# logs/ (the profiles' default out_dir, relative to the working directory) is where runs land
VOLUME ["/var/lib/hilctl/logs"]
ENTRYPOINT ["hilctl"]
CMD ["run"]
