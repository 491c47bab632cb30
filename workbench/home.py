"""The workbench home: the one directory that holds everything the workbench writes.

Layout::

    HOME/
      mlflow.db        MLflow tracking database (unless MLFLOW_TRACKING_URI points elsewhere)
      mlartifacts/     MLflow artifact store for experiments created here
      stages/          stage cache: one folder per finished stage, keyed by its identity hash
      optuna/          Optuna study storage
"""

from __future__ import annotations

import os
import urllib.parse
from dataclasses import dataclass
from pathlib import Path

from workbench.errors import WorkbenchInputError, cut

HOME_ENV = "WORKBENCH_HOME"
DEFAULT_HOME = "workbench-home"


DATABASE_FILE = "mlflow.db"
"""The home's own MLflow tracking database (unless MLFLOW_TRACKING_URI points elsewhere)."""


@dataclass(frozen=True)
class Home:
    """Paths under one workbench home directory."""

    root: Path

    @classmethod
    def resolve(cls, path: str | os.PathLike[str] | None = None) -> Home:
        """The home given explicitly, else ``$WORKBENCH_HOME``, else ``./workbench-home``."""
        chosen = os.environ.get(HOME_ENV, DEFAULT_HOME) if path is None else path
        if not str(chosen).strip():
            raise WorkbenchInputError(
                f"the home is empty (--home or {HOME_ENV}); give a folder, e.g. {DEFAULT_HOME}"
            )
        try:
            root = Path(chosen).expanduser().resolve()
            if root.exists() and not root.is_dir():
                raise WorkbenchInputError(f"home '{cut(str(root))}' is a file, not a folder")
        except RuntimeError:  # Path.resolve's "Symlink loop"
            raise WorkbenchInputError(
                f"home '{cut(str(chosen))}' is a symbolic link that loops; give a folder"
            ) from None
        except OSError as error:  # a path over PATH_MAX, a name over 255 bytes, ELOOP
            raise WorkbenchInputError(
                f"home '{cut(str(chosen))}' cannot be used ({error.strerror or error}); give "
                "a shorter path to a folder"
            ) from None
        return cls(root)

    @property
    def stages(self) -> Path:
        return self.root / "stages"

    @property
    def artifacts(self) -> Path:
        return self.root / "mlartifacts"

    @property
    def optuna(self) -> Path:
        return self.root / "optuna"

    @property
    def artifact_root(self) -> Path | None:
        """Where new experiments keep artifacts: under the home for the home's own database;
        a tracking server chooses for itself."""
        return None if os.environ.get("MLFLOW_TRACKING_URI") else self.artifacts

    @property
    def tracking_uri(self) -> str:
        """``MLFLOW_TRACKING_URI`` when set (a shared server), else the home's sqlite database."""
        database = urllib.parse.quote(str(self.root / DATABASE_FILE))  # '?', '%' are the path's
        return os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{database}"

    def has_tracking_store(self) -> bool:
        """A tracking server is configured, or the home's database exists (reading must not
        create an empty one)."""
        return bool(os.environ.get("MLFLOW_TRACKING_URI")) or (self.root / DATABASE_FILE).is_file()

    def create(self) -> Home:
        """The home's folders; a new home is private (0700: it holds the tracking database
        and, with --storage, database URLs). A home that cannot be written is an input error."""
        try:
            if not self.root.exists():
                self.root.mkdir(parents=True)
                self.root.chmod(0o700)
            for folder in (self.stages, self.artifacts, self.optuna):
                folder.mkdir(exist_ok=True)
        except OSError as error:
            raise WorkbenchInputError(
                f"home '{self.root}' cannot be written ({error.strerror or error}); "
                "choose another with --home"
            ) from None
        return self
