"""Bearer-key authentication and the caregiver/viewer split.

Every presented key is compared with every configured key in constant time (``hmac.compare_digest`` on
SHA-256 digests, so lengths do not leak either) and the loop never exits early. Keys are never logged:
they only live in ``Settings.api_keys`` (a SecretStr) and in the digests below.
"""

from __future__ import annotations

import hashlib
import hmac
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from service.settings import ApiKey, Role

# Methods that never change state; everything else needs a caregiver key.
READ_ONLY_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})

bearer_scheme = HTTPBearer(
    auto_error=False,
    description="API key: `Authorization: Bearer <key>`; caregivers may change state, viewers only read",
)


@dataclass(frozen=True)
class Principal:
    role: Role
    key_index: int  # position in API_KEYS, to tell keys apart in audit logs without revealing them


class KeyRing:
    def __init__(self, keys: list[ApiKey]) -> None:
        self._digests = [(key.role, hashlib.sha256(key.secret.encode()).digest()) for key in keys]

    def __len__(self) -> int:
        return len(self._digests)

    def identify(self, presented: str) -> Principal | None:
        presented_digest = hashlib.sha256(presented.encode()).digest()
        match: Principal | None = None
        for index, (role, digest) in enumerate(self._digests):
            # No early exit: the time taken does not depend on which key (if any) matched.
            if hmac.compare_digest(presented_digest, digest) and match is None:
                match = Principal(role=role, key_index=index)
        return match


def _unauthorized(message: str) -> HTTPException:
    return HTTPException(
        status_code=status.HTTP_401_UNAUTHORIZED, detail=message, headers={"WWW-Authenticate": "Bearer"}
    )


async def authorize(
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer_scheme)],
) -> Principal:
    """Router-wide dependency: 401 without a known key, 403 when a viewer tries to change state.

    Async: it does no I/O, so it runs on the event loop instead of costing a thread-pool hop.
    """
    if credentials is None or credentials.scheme.lower() != "bearer" or not credentials.credentials:
        raise _unauthorized("missing bearer key: send 'Authorization: Bearer <key>'")
    key_ring: KeyRing = request.app.state.key_ring
    principal = key_ring.identify(credentials.credentials)
    if principal is None:
        raise _unauthorized("unknown API key")
    if request.method not in READ_ONLY_METHODS and principal.role is not Role.CAREGIVER:
        raise HTTPException(
            status_code=status.HTTP_403_FORBIDDEN,
            detail=f"a {principal.role.value} key may only read; this needs a caregiver key",
        )
    request.state.principal = principal
    return principal


CurrentPrincipal = Annotated[Principal, Depends(authorize)]
