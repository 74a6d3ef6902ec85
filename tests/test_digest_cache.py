"""The native FMUs' source digest with its generated part kept in the cache folder: the digest of a
fresh generation, whatever the cache holds, and a new key when a file it is generated from changes."""
import hashlib

import pytest

from components.packaging import native_build as nb

MODELS = [("CgLp", 2), ("Sum", 3)]


def generated_digest(model, fmi_version):
    """The digest with the variable table and the description generated now (source_digest's recipe)."""
    kind = nb.KINDS[fmi_version]
    h = hashlib.sha256(model.encode() if fmi_version == 2 else f"{model} FMI {fmi_version}".encode())
    files, headers = nb._sources(model, kind.common)
    for name in files + headers:
        h.update(name.encode())
        h.update(nb.native_file(name).read_bytes())
    for name in kind.headers:
        h.update(nb.standard_header(nb.fmi_include_dir() / name))
    h.update(nb.variables_header(model, fmi3_variables=fmi_version == 3).encode())
    h.update(nb.model_description(nb._slaves()[model], "00000000-0000-0000-0000-000000000000"))
    h.update(nb.Path(nb.__file__).read_bytes())
    h.update((nb.Path(nb.__file__).parent / "toolchains.py").read_bytes())
    return h.hexdigest()


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("RDOB_CACHE_DIR", str(tmp_path / "cache"))
    nb.source_digest.cache_clear()
    yield tmp_path / "cache"
    nb.source_digest.cache_clear()


@pytest.mark.parametrize("model, fmi_version", MODELS)
def test_a_kept_generation_gives_the_generated_digest(cache, model, fmi_version):
    expected = generated_digest(model, fmi_version)
    assert nb.source_digest(model, fmi_version) == expected            # generated and kept
    assert list(cache.glob("native-descriptions-*.json"))
    nb.source_digest.cache_clear()
    assert nb.source_digest(model, fmi_version) == expected            # read back


def test_a_damaged_or_foreign_cache_file_is_generated_again(cache):
    expected = generated_digest("CgLp", 2)
    nb.source_digest("CgLp", 2)
    (kept,) = cache.glob("native-descriptions-*.json")
    for text in ("{not json", '{"key": "other", "generated": {"CgLp FMI 2": "x"}}', "[]"):
        kept.write_text(text)
        nb.source_digest.cache_clear()
        assert nb.source_digest("CgLp", 2) == expected


def test_an_unwritable_cache_folder_still_gives_the_digest(tmp_path, monkeypatch):
    (tmp_path / "file").write_text("")
    monkeypatch.setenv("RDOB_CACHE_DIR", str(tmp_path / "file" / "cache"))       # below a file: not creatable
    nb.source_digest.cache_clear()
    try:
        assert nb.source_digest("Sum", 2) == generated_digest("Sum", 2)
    finally:
        nb.source_digest.cache_clear()


def test_the_key_changes_with_a_file_the_generation_reads(tmp_path, monkeypatch):
    source = tmp_path / "pkg" / "slave.py"
    source.parent.mkdir()
    source.write_text("DEFAULT = 1.0\n")
    monkeypatch.setattr(nb, "_generator_roots", lambda: (tmp_path,))
    keys = []
    for text in ("DEFAULT = 1.0\n", "DEFAULT = 2.0\n"):
        source.write_text(text)
        nb._generator_key.cache_clear()
        keys.append(nb._generator_key())
    nb._generator_key.cache_clear()
    assert keys[0] != keys[1]
