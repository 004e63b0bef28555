"""The HTTP side's helpers: authentication and roles (``auth``), dependencies (``deps``), the request limits
(``http_guard``), health and readiness (``health``), the OpenAPI description (``openapi``), shared responses and
parameters, the dashboard's pages and the floor's live view (``dashboard``, ``live``)."""
