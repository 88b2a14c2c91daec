"""mkdocs hook: the site is a view of the repository's markdown.

The pages of ``docs/`` are the site's pages as they are; ``README.md`` becomes its home page
(``index.md``), and the READMEs of the robots and of the example plugins become pages under their
own paths (``robots/humanoid25/README.md``, ``plugins/lccfw-cma/README.md``). Every file keeps the
relative links that work where it lies in the repository (on GitHub, in an editor); before mkdocs
reads a page, each link is rewritten to the site page of its target, so that mkdocs itself checks
every link and anchor of all these files (``strict: true``). A link to a repository file that is
not in the site is left as it is, and mkdocs reports it as not found.
"""

from __future__ import annotations

import posixpath
import re
from pathlib import Path

from mkdocs.structure.files import File, Files

#: repository path -> site path of the markdown files outside docs/ that the site shows
EXTRA = {"README.md": "index.md"}
EXTRA_GLOBS = ("robots/README.md", "robots/*/README.md", "plugins/*/README.md")
LINK = re.compile(r"(\]\()([^)\s]+)(\))")
FENCE = re.compile(r"^```.*?^```", flags=re.M | re.S)


def _root(config) -> Path:
    return Path(config.config_file_path).resolve().parent


def _extra(root: Path) -> dict[str, str]:
    found = dict(EXTRA)
    for pattern in EXTRA_GLOBS:
        found.update(
            {p.relative_to(root).as_posix(): p.relative_to(root).as_posix() for p in sorted(root.glob(pattern))}
        )
    return found


def on_files(files: Files, config) -> Files:
    root = _root(config)
    for repo_path, site_path in _extra(root).items():
        files.append(File.generated(config, site_path, abs_src_path=str(root / repo_path)))
    return files


def _site_path(repo_path: str, extra: dict[str, str], docs: str) -> str | None:
    if repo_path in extra:
        return extra[repo_path]
    if repo_path.startswith(docs + "/"):
        return repo_path[len(docs) + 1 :]
    return None


def on_page_markdown(markdown: str, page, config, files: Files) -> str:
    root = _root(config)
    docs = Path(config.docs_dir).resolve().relative_to(root).as_posix()
    extra = _extra(root)
    by_site = {site: repo for repo, site in extra.items()}
    src = page.file.src_uri
    page_repo = by_site.get(src, f"{docs}/{src}")

    def rewrite(match: re.Match) -> str:
        target = match.group(2)
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, flags=re.I) or target.startswith(("#", "/")):
            return match.group(0)
        path, _, anchor = target.partition("#")
        repo_target = posixpath.normpath(posixpath.join(posixpath.dirname(page_repo), path))
        site = _site_path(repo_target, extra, docs)
        if site is None:
            return match.group(0)
        new = posixpath.relpath(site, posixpath.dirname(src) or ".") + (f"#{anchor}" if anchor else "")
        return match.group(1) + new + match.group(3)

    # rewrite outside fenced code blocks only
    out, last = [], 0
    for fence in FENCE.finditer(markdown):
        out.append(LINK.sub(rewrite, markdown[last : fence.start()]))
        out.append(fence.group(0))
        last = fence.end()
    out.append(LINK.sub(rewrite, markdown[last:]))
    return "".join(out)
