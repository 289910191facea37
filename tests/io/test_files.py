import pytest

from torchrl_cmdp.io.files import write_block


def test_write_block_replaces_its_block_only_and_creates_a_missing_file(tmp_path):
    path = tmp_path / "results.md"
    write_block(path, "table", "| a |\n")
    assert path.read_text() == "<!-- table -->\n| a |\n<!-- /table -->\n"
    path.write_text("intro\n" + path.read_text() + "\nwritten by hand\n")
    write_block(path, "table", "| b |\n| c |")
    assert path.read_text() == "intro\n<!-- table -->\n| b |\n| c |\n<!-- /table -->\n\nwritten by hand\n"
    path.write_text(path.read_text() + "<!-- other -->\nold\n<!-- /other -->\n")
    write_block(path, "other", "new")
    assert path.read_text().endswith("written by hand\n<!-- other -->\nnew\n<!-- /other -->\n")
    assert "| b |\n| c |" in path.read_text()


@pytest.mark.parametrize("text", ["no markers\n", "<!-- /table -->\n<!-- table -->\n", "<!-- table -->\nopen\n"])
def test_write_block_refuses_a_file_without_its_block_and_leaves_it(tmp_path, text):
    path = tmp_path / "results.md"
    path.write_text(text)
    with pytest.raises(ValueError, match=r"has no <!-- table --> … <!-- /table --> block"):
        write_block(path, "table", "| a |")
    assert path.read_text() == text
