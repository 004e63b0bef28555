# Container image of the service. Build from the repository root:
#   docker build -f deploy/Dockerfile -t wheelchair-nav .
#   docker run --env-file deploy/wheelchair-nav.env -v wcn-data:/var/lib/wheelchair-nav -p 8000:8000 wheelchair-nav
# On SQLite run one container per database file; on PostgreSQL several (see deploy/compose.yaml).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 \
    WHEELCHAIR_NAV_DATABASE_URL=sqlite:////var/lib/wheelchair-nav/wheelchair_nav.db \
    WHEELCHAIR_NAV_HOST=0.0.0.0 \
    NUMBA_CACHE_DIR=/var/cache/wheelchair-nav/numba

RUN useradd --system --home-dir /var/lib/wheelchair-nav --create-home wheelchair-nav \
    && mkdir -p /var/cache/wheelchair-nav/numba && chown wheelchair-nav /var/cache/wheelchair-nav/numba

WORKDIR /opt/wheelchair-nav
COPY pyproject.toml README.md ./
COPY planner ./planner
COPY floorplans ./floorplans
COPY service ./service
RUN pip install --no-cache-dir .

USER wheelchair-nav
WORKDIR /var/lib/wheelchair-nav
VOLUME ["/var/lib/wheelchair-nav"]
EXPOSE 8000
HEALTHCHECK --interval=10s --timeout=3s CMD python -c "import urllib.request, os; urllib.request.urlopen('http://127.0.0.1:' + os.environ.get('WHEELCHAIR_NAV_PORT', '8000') + '/healthz')"
# Migrations run at start-up; SIGTERM stops moving chairs and records their trips as interrupted.
STOPSIGNAL SIGTERM
CMD ["wheelchair-nav", "serve"]
