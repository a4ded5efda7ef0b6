# One image for the cocarry services: `docker compose up` picks the sub-command per service.
FROM python:3.11-slim
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 MUJOCO_GL=disable
WORKDIR /opt/cocarry
COPY pyproject.toml README.md ./
COPY cfg ./cfg
COPY protocol ./protocol
COPY sim ./sim
COPY control ./control
COPY robot ./robot
COPY services ./services
COPY web_ui ./web_ui
COPY tools ./tools
COPY benchmarks ./benchmarks
RUN pip install --no-cache-dir .
ENTRYPOINT ["cocarry"]
