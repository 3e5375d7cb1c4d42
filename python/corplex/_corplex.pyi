"""Type stubs of corplex's native module (``corplex._corplex``).

The public API is re-exported by ``corplex``; its functions are typed in
``corplex/__init__.py``. This stub types ``Profile`` and the native calls.
"""

from typing import Any, Dict, List, Optional, Sequence, Tuple

__version__: str

class Profile:
    """A corpus profile: the counts from which every metric of the five
    groups is recomputed, in the format of ``corplex report``'s
    ``profiles/<id>.json`` (format 2). Profiles of disjoint parts of one
    corpus merge exactly, in any order and grouping. Immutable; equal when
    their JSON is equal; picklable."""

    @property
    def id(self) -> str:
        """The corpus id (``name=`` of :func:`corplex.profile`)."""
    @property
    def items(self) -> int:
        """Items counted."""
    @property
    def shards(self) -> Optional[Tuple[int, List[int]]]:
        """``(N, [indices])`` for shard profiles, ``None`` for a whole
        corpus or a part of texts."""
    @property
    def complete(self) -> bool:
        """Whether every shard is in."""
    def merge(self, other: "Profile") -> "Profile":
        """The merge of this profile and ``other`` (a new profile). Parts of
        texts (made without ``shard``) merge with any other part of the
        same name and options; shard profiles merge as ``corplex merge``
        merges them (disjoint shards of one corpus). ``ValueError`` with the
        field that differs otherwise."""
    def __add__(self, other: "Profile") -> "Profile": ...
    def __radd__(self, other: Any) -> "Profile":
        """``0 + p`` is ``p``, so ``sum(profiles)`` works."""
    def metrics(self, entropy_base: str = "2", entropy_norm: str = "family") -> Dict[str, Any]:
        """The metrics recomputed from the profile: the dict of one corpus
        of ``corplex analyze --json``."""
    def to_json(self) -> str:
        """The profile as pretty, deterministic JSON."""
    @staticmethod
    def from_json(s: str) -> "Profile":
        """A profile from its JSON; ``ValueError`` naming the line or field."""
    def __eq__(self, other: object) -> bool: ...
    def __reduce__(self) -> Tuple[Any, Tuple[str]]: ...

def analyze_texts(texts: Any, arrow: bool, name: str, opts: Dict[str, Any]) -> str: ...
def profile_of_texts(
    texts: Any, arrow: bool, name: str, opts: Dict[str, Any], shard: Optional[str] = None
) -> Profile: ...
def analyze_file(spec: str, opts: Dict[str, Any], shard: Optional[str] = None) -> str: ...
def profile_file(spec: str, opts: Dict[str, Any], shard: Optional[str] = None) -> Profile: ...
def read_texts(spec: str, opts: Dict[str, Any]) -> List[str]: ...
def spec_name(spec: str) -> str: ...
def metrics_json(profiles: Sequence[Profile], opts: Dict[str, Any]) -> str: ...
def write_metrics(dir: str, profiles: Sequence[Profile], opts: Dict[str, Any]) -> None: ...
