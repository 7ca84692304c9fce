# One image for every navstack process (sim, localization, planner, controller, viz, and the
# `navstack` CLI); docker-compose.yml picks the module each container runs.
#
#   docker build -t navstack:0.1.0 .
#   docker run --rm navstack:0.1.0 python -m services.planner --connect tcp/ROUTER_HOST:7447 \
#       --config /app/launch/profiles/default.toml
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app

# Dependencies first, from pyproject.toml alone, so editing the code does not re-download them.
COPY pyproject.toml README.md ./
RUN pip install . && pip uninstall -y navstack

# Then the code itself (and the profiles and worlds the services read from /app/launch).
COPY common/ common/
COPY services/ services/
COPY launch/ launch/
RUN pip install --no-deps . && python -c "import common, services, launch.cli"

CMD ["navstack", "--help"]
