"""The documentation line that ends each --help: the built page when there is one, the Markdown page otherwise."""

from text2mesh import docs_links
from text2mesh.docs_links import docs_link


def test_a_built_site_is_linked_by_its_file_address(tmp_path, monkeypatch):
    page = tmp_path / "reference" / "cli" / "stylize.html"
    page.parent.mkdir(parents=True)
    page.write_text("<html></html>")
    monkeypatch.setattr(docs_links, "_SITE", tmp_path)
    assert docs_link("reference/cli/stylize") == f"documentation: {page.as_uri()}"
    assert docs_link("reference/cli/bake") == "documentation: docs/reference/cli/bake.md (make docs builds the site)"


def test_without_a_site_the_checkout_page_is_named(tmp_path, monkeypatch):
    monkeypatch.setattr(docs_links, "_SITE", tmp_path / "not-built")
    assert docs_link("tutorials/batch") == "documentation: docs/tutorials/batch.md (make docs builds the site)"


def test_outside_a_checkout_the_repository_is_named(tmp_path, monkeypatch):
    monkeypatch.setattr(docs_links, "_SITE", tmp_path / "not-built")
    monkeypatch.setattr(docs_links, "_CHECKOUT", tmp_path)  # an installed package: no docs folder beside it
    assert docs_link("index") == ("documentation: docs/index.md in text2mesh's source repository "
                                  "(make docs builds the site)")
