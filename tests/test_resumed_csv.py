"""progress.csv continued across a resume: rows up to the checkpoint kept, later ones dropped."""
import csv

from thick_agents.resumed_csv import ResumedCSVOutputFormat, rows_up_to


def test_rows_up_to_keeps_the_rows_logged_up_to_the_checkpoint():
    text = "loss,time/updates\n0.5,25\n0.4,50\n0.3,75\n"
    assert rows_up_to(text, "time/updates", 50) == (["loss", "time/updates"], "loss,time/updates\n0.5,25\n0.4,50\n")
    assert rows_up_to(text, "time/updates", 0)[1] == "loss,time/updates\n"
    assert rows_up_to(text, "other", 0)[1] == text         # no step column: nothing to judge, kept whole
    assert rows_up_to("", "time/updates", 10) == ([], "")


def test_resumed_output_appends_and_widens_like_sb3(tmp_path):
    path = tmp_path / "progress.csv"
    path.write_text("loss,time/updates\n0.5,25\n0.4,50\n0.3,75\n")
    out = ResumedCSVOutputFormat(path, "time/updates", 50)
    out.write({"loss": 0.35, "time/updates": 75}, {})
    assert path.read_text() == "loss,time/updates\n0.5,25\n0.4,50\n0.35,75\n"
    out.write({"loss": 0.2, "time/updates": 100, "extra": 1}, {})   # a new key: SB3 rewrites the header
    out.close()
    assert path.read_text() == "loss,time/updates,extra\n0.5,25,\n0.4,50,\n0.35,75,\n0.2,100,1\n"


def test_a_fresh_file_starts_empty(tmp_path):
    out = ResumedCSVOutputFormat(tmp_path / "progress.csv", "time/updates", 0)
    out.write({"loss": 1.0, "time/updates": 25}, {})
    out.close()
    with open(tmp_path / "progress.csv", newline="") as f:    # SB3 orders new keys as a set does
        assert list(csv.DictReader(f)) == [{"loss": "1.0", "time/updates": "25"}]
