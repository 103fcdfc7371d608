"""Every link in the repository's markdown resolves (issue 29, item 5).

For each tracked ``.md`` file (README.md, docs/**, deploy/README.md, examples/**,
the generated docs/sweep/** pages) and the markdown cells of each tracked
notebook: a relative link names a file or folder of the repository, an
``#anchor`` names a heading of the page it points into (GitHub's slugs), and
an http(s) link is well formed (nothing is fetched: the tests run offline).
A prose pointer to a page's section, ``(README, "Configuration")`` in a
docstring or ``the section "The time cap" of fidelity.md``, names a heading
that page has. Each check has its negative control through the same function.
"""
import json
import os
import re
import subprocess
import unicodedata
from urllib.parse import unquote, urlsplit

ROOT = os.path.normpath(os.path.join(os.path.dirname(__file__), ".."))

FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,})")
ATX = re.compile(r"^ {0,3}(#{1,6})[ \t]+(.*?)(?:[ \t]+#+)?[ \t]*$")
SETEXT = re.compile(r"^ {0,3}(=+|-+)[ \t]*$")
CODE_SPAN = re.compile(r"(`+)(?:(?!\1).)+?\1", re.S)
# [text](target "title") and ![alt](target); the text may hold one level of
# brackets and span lines (a wrapped paragraph)
INLINE = re.compile(r"!?\[((?:[^\[\]]|\[[^\[\]]*\])*)\]\(\s*(<[^>\n]*>|[^\s()]*(?:\([^\s()]*\)[^\s()]*)*)"
                    r"(?:\s+(?:\"[^\"]*\"|'[^']*'|\([^)]*\)))?\s*\)")
REF_DEF = re.compile(r"^ {0,3}\[([^\]]+)\]:\s*(<[^>]*>|\S+)", re.M)
REF_USE = re.compile(r"(?<![\]\\\w])\[((?:[^\[\]]|\[[^\[\]]*\])+)\]\[([^\]]*)\]")
AUTOLINK = re.compile(r"<((?:https?|mailto):[^>\s]*)>")
BARE_URL = re.compile(r"(?<![<(\w+/])https?://[^\s<>)\]|`]+")      # GitHub autolinks these
HTML_ANCHOR = re.compile(r"<a\s[^>]*\b(?:name|id)=[\"']([^\"']+)[\"']", re.I)
HTML_LINK = re.compile(r"<(?:a|img)\s[^>]*\b(?:href|src)=[\"']([^\"']+)[\"']", re.I)
LINE_ANCHOR = re.compile(r"L(\d+)(?:C\d+)?(?:-L(\d+)(?:C\d+)?)?")
HOST = re.compile(r"^(?:[A-Za-z0-9](?:[A-Za-z0-9-]*[A-Za-z0-9])?\.)+[A-Za-z]{2,}$"
                  r"|^localhost$|^\d{1,3}(?:\.\d{1,3}){3}$")


SKIP_DIRS = {"__pycache__", "build", "dist", "results", "node_modules", "venv"}


def tracked(root: str = ROOT) -> list:
    """The repository's tracked files (relative paths), or every file under
    root when it is not a git work tree (a temporary directory in a test)."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=root, capture_output=True,
                             check=True).stdout.decode()
        files = [f for f in out.split("\0") if f]
        if files:
            return files
    except (OSError, subprocess.CalledProcessError):
        pass
    out = []
    for d, dirs, fs in os.walk(root):
        # not the repository's own: a venv, caches, build output, results
        dirs[:] = [x for x in dirs if not x.startswith(".") and x not in SKIP_DIRS
                   and not x.endswith(".egg-info")]
        out += [os.path.relpath(os.path.join(d, f), root) for f in fs]
    return out


def markdown_of(path: str) -> str:
    """A page's markdown: the file, or a notebook's markdown cells one after
    another (a blank line between them)."""
    with open(path, encoding="utf-8") as fh:
        text = fh.read()
    if path.endswith(".ipynb"):
        cells = json.loads(text).get("cells", [])
        text = "\n\n".join("".join(c.get("source", "")) for c in cells
                           if c.get("cell_type") == "markdown")
    return text


def blank_fences(text: str) -> str:
    """The text with fenced code blocks blanked (their lines kept empty, so
    offsets still give line numbers): a heading in a fence is not one."""
    lines, fence = [], None
    for line in text.split("\n"):
        m = FENCE.match(line)
        if fence is None and m:
            fence = m.group(1)
            lines.append("")
        elif fence is not None:
            if m and m.group(1)[0] == fence[0] and len(m.group(1)) >= len(fence) \
                    and not line.strip()[len(m.group(1)):].strip():
                fence = None
            lines.append("")
        else:
            lines.append(line)
    return "\n".join(lines)


def blank_code(text: str) -> str:
    """The text with fenced code blocks and code spans blanked (newlines kept):
    a link in code is not a link."""
    return CODE_SPAN.sub(lambda m: re.sub(r"[^\n]", " ", m.group(0)), blank_fences(text))


def slug(heading: str) -> str:
    """GitHub's anchor for a heading's text, before de-duplication: markup
    reduced to its text, lowercase, every character that is not a letter, a
    digit, '-', '_' or a space dropped, each space a '-'."""
    text = re.sub(r"!?\[((?:[^\[\]]|\[[^\[\]]*\])*)\]\([^)]*\)", r"\1", heading)  # links
    text = re.sub(r"<[^>]+>", "", text)                                           # html tags
    text = text.replace("`", "").replace("*", "")
    text = re.sub(r"(?<!\w)_+|_+(?!\w)", "", text)       # _emphasis_, not snake_case
    out = []
    for ch in text.strip().lower():
        if ch == " ":
            out.append("-")
        elif ch in "-_" or unicodedata.category(ch)[0] in "LNM":
            out.append(ch)
    return "".join(out)


def anchors(text: str) -> set:
    """Every anchor of a page: its headings' slugs, a repeated one with -1,
    -2, ... as GitHub numbers them, and explicit <a name|id=...>."""
    seen, counts = set(), {}
    prose = blank_fences(text).split("\n")
    for i, line in enumerate(prose):
        m = ATX.match(line)
        title = m.group(2) if m else None
        if title is None and i > 0 and SETEXT.match(line) and prose[i - 1].strip() \
                and not prose[i - 1].lstrip().startswith(("|", "-", "*", ">")) \
                and not SETEXT.match(prose[i - 1]) and not ATX.match(prose[i - 1]):
            title = prose[i - 1].strip()
        if title is None:
            continue
        base = slug(title)
        if base in seen:
            n = counts.get(base, 0)
            while True:
                n += 1
                candidate = f"{base}-{n}"
                if candidate not in seen:
                    break
            counts[base] = n
        else:
            candidate = base
        seen.add(candidate)
    seen.update(a for a in HTML_ANCHOR.findall(text))
    return seen


def headings(text: str) -> list:
    """The headings' texts of a page, in order, markup reduced to its text."""
    out = []
    for line in blank_fences(text).split("\n"):
        m = ATX.match(line)
        if m:
            t = re.sub(r"\[((?:[^\[\]]|\[[^\[\]]*\])*)\]\([^)]*\)", r"\1", m.group(2))
            out.append(t.replace("`", "").replace("*", "").strip())
    return out


def links(text: str) -> list:
    """(line, target) of every link and image in a page, code excluded."""
    prose = blank_code(text)
    defs = {k.lower(): v.strip("<>") for k, v in REF_DEF.findall(prose)}
    found = []

    def line_of(offset):
        return prose.count("\n", 0, offset) + 1

    for m in INLINE.finditer(prose):
        found.append((line_of(m.start()), m.group(2).strip("<>")))
    for m in REF_USE.finditer(prose):
        label = (m.group(2) or m.group(1)).lower()
        found.append((line_of(m.start()), defs.get(label, f"[undefined reference: {label}]")))
    for m in AUTOLINK.finditer(prose):
        found.append((line_of(m.start()), m.group(1)))
    bare = INLINE.sub(lambda m: re.sub(r"[^\n]", " ", m.group(0)), AUTOLINK.sub(
        lambda m: re.sub(r"[^\n]", " ", m.group(0)), prose))
    for m in BARE_URL.finditer(bare):
        found.append((line_of(m.start()), m.group(0).rstrip(".,:;!?'\"")))
    for m in HTML_LINK.finditer(prose):
        found.append((line_of(m.start()), m.group(1)))
    for m in REF_DEF.finditer(prose):
        found.append((line_of(m.start()), m.group(2).strip("<>")))
    return found


def external_problem(target: str):
    """Why an absolute URL is malformed, or None (its form only: not fetched)."""
    parts = urlsplit(target)
    if parts.scheme == "mailto":
        return None if re.fullmatch(r"[^@\s]+@[^@\s]+\.[^@\s]+", parts.path) else "malformed mailto"
    if parts.scheme not in ("http", "https"):
        return f"scheme {parts.scheme!r} (only relative links, http and https)"
    if any(c.isspace() for c in target):
        return "whitespace in the URL"
    try:
        host = parts.hostname or ""
        parts.port                                   # a bad port raises
    except ValueError as exc:
        return f"malformed URL ({exc})"
    if not HOST.match(host):
        return f"malformed host {host!r}"
    return None


def check_page(path: str, root: str = ROOT, files=None, cache=None) -> list:
    """``page:line: target: problem`` for every link of the page at ``path``
    (inside ``root``) that does not resolve. ``files`` is the set of the
    repository's files (relative paths); by default the filesystem decides."""
    cache = {} if cache is None else cache
    rel = os.path.relpath(path, root)
    text = markdown_of(path)
    problems = []

    def page_anchors(p):
        if p not in cache:
            cache[p] = anchors(markdown_of(os.path.join(root, p)))
        return cache[p]

    def exists(p):
        if files is None:
            return os.path.exists(os.path.join(root, p))
        return p in files or any(f.startswith(p + "/") for f in files)

    for line, target in links(text):
        where = f"{rel}:{line}: {target}"
        if target.startswith("[undefined reference"):
            problems.append(f"{where}: no such reference definition")
            continue
        if not target:
            problems.append(f"{where}: empty link")
            continue
        if re.match(r"^[A-Za-z][A-Za-z0-9+.-]*:", target):
            why = external_problem(target)
            if why:
                problems.append(f"{where}: {why}")
            continue
        if target.startswith("//"):
            problems.append(f"{where}: protocol-relative URL")
            continue
        path_part, _, anchor = target.partition("#")
        path_part = unquote(path_part.split("?")[0])
        if path_part:
            base = "" if path_part.startswith("/") else os.path.dirname(rel)
            dest = os.path.normpath(os.path.join(base, path_part.lstrip("/")))
            if dest == ".." or dest.startswith("../"):
                problems.append(f"{where}: outside the repository")
                continue
        else:
            dest = rel
        if dest != "." and not exists(dest):
            problems.append(f"{where}: no such file")
            continue
        if not anchor:
            continue
        anchor = unquote(anchor)
        if dest.endswith((".md", ".ipynb")):
            if anchor not in page_anchors(dest):
                problems.append(f"{where}: no heading #{anchor} in {dest}")
        elif os.path.isfile(os.path.join(root, dest)):
            m = LINE_ANCHOR.fullmatch(anchor)
            if not m:
                problems.append(f"{where}: #{anchor} into a file that has no headings")
            else:
                with open(os.path.join(root, dest), "rb") as fh:
                    n = fh.read().count(b"\n") + 1
                if max(int(m.group(1)), int(m.group(2) or 0)) > n:
                    problems.append(f"{where}: {dest} has {n} lines")
        else:
            problems.append(f"{where}: #{anchor} into a folder")
    return problems


# -- prose pointers to a section: (README, "Configuration"), the section "X" of Y.md --

POINTER = re.compile(r"\b((?:[\w.-]+/)*[\w.-]*README(?:\.md)?|(?:[\w.-]+/)*[\w.-]+\.md)[,:]?\s+"
                     r"(?:section\s+)?[\"“]([^\"”]{1,100})[\"”]")
# in a page, a pointer to its own section: (below, "X"), see "X" above
HERE = re.compile(r"\b(?:below|above)[,:]?\s+[\"“]([^\"”]{1,100})[\"”]"
                  r"|\bsee\s+[\"“]([^\"”]{1,100})[\"”]\s+(?:below|above)\b")
SECTION_OF = re.compile(r"(?:the\s+)?section\s+[\"“]([^\"”]{1,100})[\"”]\s+of\s+\[?([\w./-]+\.md)")


def section_pointers(text: str, here=None):
    """(line, page, heading) of every pointer in prose to a page's section;
    ``here``: the page itself, for a markdown page's (below, "X")."""
    if here is not None:
        for m in HERE.finditer(text):
            title = " ".join((m.group(1) or m.group(2)).split())
            yield text.count("\n", 0, m.start()) + 1, here, title
    for pattern, page_group, title_group in ((POINTER, 1, 2), (SECTION_OF, 2, 1)):
        for m in pattern.finditer(text):
            # a title wrapped onto the next line of a comment loses the comment's mark
            title = re.sub(r"\n\s*(?:#|//)?\s*", " ", m.group(title_group))
            yield text.count("\n", 0, m.start()) + 1, m.group(page_group), " ".join(title.split())


def resolve_page(page: str, where: str, root: str):
    """The repository path a pointer's page names, or None: relative to the
    pointing file, then to the root; a bare README is the top one."""
    if page == where:
        return page                         # the page's own section
    if page in ("README", "README.md"):
        return "README.md"
    page = page if page.endswith(".md") else page + ".md"
    for base in (os.path.dirname(where), "docs", ""):
        p = os.path.normpath(os.path.join(base, page))
        if os.path.isfile(os.path.join(root, p)):
            return p
    return None


def check_pointers(path: str, root: str = ROOT, cache=None) -> list:
    """``file:line: page, "heading": problem`` for every section pointer in a
    file's prose (a .md page, or a source file's comments and strings) whose
    page is missing or has no heading that begins with those words."""
    cache = {} if cache is None else cache
    rel = os.path.relpath(path, root)
    with open(path, encoding="utf-8", errors="replace") as fh:
        text = fh.read()
    problems = []
    here = rel if rel.endswith(".md") else None
    for line, page, title in section_pointers(text, here):
        dest = resolve_page(page, rel, root)
        where = f'{rel}:{line}: {page}, "{title}"'
        if dest is None:
            problems.append(f"{where}: no such page")
            continue
        if dest not in cache:
            cache[dest] = [h.lower() for h in headings(markdown_of(os.path.join(root, dest)))]
        want = title.lower().rstrip(".")
        if not any(h == want or h.startswith(want) for h in cache[dest]):
            problems.append(f"{where}: {dest} has no such section")
    return problems


# -- the repository ----------------------------------------------------------------

POINTER_SOURCES = (".py", ".sh", ".toml", ".yaml", ".yml", ".json5", ".md", ".cfg", "run")


def pages(files) -> list:
    return sorted(f for f in files if f.endswith(".md") or f.endswith(".ipynb"))


def test_every_markdown_link_and_anchor_resolves():
    # tracked and present (a file deleted in the work tree is no link target)
    files = {f for f in tracked() if os.path.exists(os.path.join(ROOT, f))}
    todo = pages(files)
    assert "README.md" in todo and "deploy/README.md" in todo
    assert any(f.startswith("docs/sweep/") for f in todo)
    assert any(f.startswith("examples/") for f in todo)
    cache, problems = {}, []
    for page in todo:
        problems += check_page(os.path.join(ROOT, page), ROOT, files, cache)
    assert not problems, "links that do not resolve:\n" + "\n".join(problems)


def test_every_prose_pointer_to_a_section_names_one_that_exists():
    files = tracked()
    this = os.path.relpath(__file__, ROOT)      # its controls' pointers are broken on purpose
    todo = [f for f in files if f.endswith(POINTER_SOURCES) and f != this
            and os.path.isfile(os.path.join(ROOT, f))]
    cache, problems = {}, []
    for f in todo:
        problems += check_pointers(os.path.join(ROOT, f), ROOT, cache)
    assert not problems, "pointers to sections that do not exist:\n" + "\n".join(problems)


def test_the_repository_pages_have_links_to_check():
    """Not vacuous: the README links into docs/ with anchors, and the pages
    are found through git (or the filesystem)."""
    found = links(markdown_of(os.path.join(ROOT, "README.md")))
    assert sum(1 for _, t in found if t.startswith("docs/")) >= 5
    assert any("#" in t for _, t in found)


# -- negative controls, through the same functions ------------------------------------

def test_outside_git_the_pages_are_the_repositorys_own(tmp_path):
    """Without git (an unpacked sdist), the files are found by walking the
    tree, and a venv's or a cache's pages are not the repository's."""
    _page(tmp_path, "docs/a.md", "# A\n")
    _page(tmp_path, ".venv/lib/site-packages/x/README.md", "[broken](nowhere.md)\n")
    _page(tmp_path, "subcdm.egg-info/README.md", "[broken](nowhere.md)\n")
    assert pages(tracked(str(tmp_path))) == ["docs/a.md"]


def _page(tmp_path, name, text):
    p = tmp_path / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text, encoding="utf-8")
    return str(p)


def test_a_broken_file_link_and_a_broken_anchor_fail(tmp_path):
    _page(tmp_path, "docs/other.md", "# Other page\n\n## A section: `x`, done\n")
    _page(tmp_path, "core/params.py", "X = 1\n")
    page = _page(tmp_path, "README.md", (
        "# Top\n\n"
        "[good](docs/other.md#a-section-x-done) [code](core/params.py) [self](#top)\n"
        "[gone](docs/missing.md) [bad anchor](docs/other.md#no-such-section)\n"
        "[wrapped\ntext](#nowhere) [code gone](core/nothing.py) [line](core/params.py#L9)\n"
        "[out](../elsewhere.md) [web](https://rerun.io) [bad web](https://no-dot/)\n"
        "bare https://rerun.io/docs, and bare https://bad_host/x.\n"
        "`[in code](docs/missing-too.md)`\n"
        "```\n[fenced](docs/missing-three.md)\n```\n"))
    problems = check_page(page, str(tmp_path))
    text = "\n".join(problems)
    assert len(problems) == 8, text
    assert "README.md:8: https://bad_host/x: malformed host 'bad_host'" in text
    assert "README.md:4: docs/missing.md: no such file" in text
    assert "README.md:4: docs/other.md#no-such-section: no heading #no-such-section" in text
    assert "README.md:5: #nowhere: no heading #nowhere in README.md" in text
    assert "core/nothing.py: no such file" in text
    assert "core/params.py#L9: core/params.py has 2 lines" in text
    assert "../elsewhere.md: outside the repository" in text
    assert "https://no-dot/: malformed host 'no-dot'" in text
    assert "missing-too" not in text and "missing-three" not in text    # code is not a link


def test_github_slugs_and_duplicate_headings():
    assert slug("Watching a recording from anywhere: `subcdm view --web`") == \
        "watching-a-recording-from-anywhere-subcdm-view---web"
    assert slug("The paper's scale (issue 30): measured cost") == \
        "the-papers-scale-issue-30-measured-cost"
    assert slug("Does it reproduce the paper? Fidelity and model notes") == \
        "does-it-reproduce-the-paper-fidelity-and-model-notes"
    assert slug("snake_case and *emphasis*") == "snake_case-and-emphasis"
    got = anchors("# Notes\n## Notes\n```\n# Notes\n```\n## Notes\nSetext\n---\n")
    assert got == {"notes", "notes-1", "notes-2", "setext"}
    assert "notes-3" not in got           # a heading inside a fence is not one


def test_a_pointer_to_a_missing_section_fails(tmp_path):
    _page(tmp_path, "README.md", "# Top\n\n## Configuration\n")
    _page(tmp_path, "docs/fidelity.md", "# Fidelity\n\n## The time cap\n")
    src = _page(tmp_path, "core/params.py", (
        '"""Values (README.md, "Configuration": what they are)."""\n'
        '# the reading (README, "Model notes")\n'
        '# see docs/fidelity.md, "The time cap"\n'
        '# and the section "The time cap" of docs/fidelity.md; the section "Gone" of fidelity.md\n'
        '# (nowhere.md, "Anything"); wrapped (README, "Config-\n# uration")\n'))
    page = _page(tmp_path, "docs/page.md", (
        '# Page\n\n## Credentials and access control\n\n'
        'mode 0600 (see "Credentials" below); the image (below, "Your own strategy in the image")\n'))
    assert [p.split(": ", 1)[1] for p in check_pointers(page, str(tmp_path))] == [
        'docs/page.md, "Your own strategy in the image": docs/page.md has no such section']
    problems = check_pointers(src, str(tmp_path))
    text = "\n".join(problems)
    assert len(problems) == 4, text
    assert 'README, "Config- uration": README.md has no such section' in text
    assert 'core/params.py:2: README, "Model notes": README.md has no such section' in text
    assert '"Gone": docs/fidelity.md has no such section' in text
    assert 'nowhere.md, "Anything": no such page' in text


# -- the README's two set-up commands are a contract: .ci/run runs the second ------------

def setup_commands(readme: str) -> list:
    """The one-line commands of the README's set-up section's code blocks."""
    section = re.split(r"^## ", readme, flags=re.M)
    setup = next((s for s in section if s.lower().startswith("set-up")), "")
    return re.findall(r"^```bash\n(.*)\n```$", setup, flags=re.M)


def ci_command(ci: str) -> str:
    """The command .ci/run runs: its last line that is not a comment or shell set-up."""
    lines = [ln.strip() for ln in ci.split("\n") if ln.strip() and not ln.startswith("#")]
    return [ln for ln in lines if not ln.startswith(("set ", "cd "))][-1]


def test_the_readme_test_command_is_what_ci_runs():
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as fh:
        commands = setup_commands(fh.read())
    with open(os.path.join(ROOT, ".ci", "run"), encoding="utf-8") as fh:
        ci = ci_command(fh.read())
    assert len(commands) == 2, commands
    main_job, tests = commands
    assert tests == ci
    assert main_job.startswith("python3 -m venv .venv && .venv/bin/pip install -e . && "
                               ".venv/bin/subcdm run ")
    # negative control: a README whose test command drifted from .ci/run's
    drifted = "## Set-up: two commands\n\n```bash\n" + main_job + "\n```\n\n```bash\n" + \
        tests.replace("-m pytest", "-m pytest -x") + "\n```\n"
    assert setup_commands(drifted)[1] != ci
