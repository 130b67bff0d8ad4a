"""The Session tab: pick a session, create one (dataset folder under the data roots, uploaded zip,
synthetic scenario), export its ground truth."""

from __future__ import annotations

from pathlib import Path

from app.web.context import ClientView, Panel
from app.web.zipimport import DiskUpload


class SessionPanel(Panel):
    """Pick a session, create one (dataset folder under the data roots, uploaded zip, synthetic), export."""

    def __init__(self, view: ClientView) -> None:
        super().__init__(view)
        from app.web import sessions_ui as sui

        self.sui = sui
        gui = view.client.gui
        ctx = view.ctx
        self.current = gui.add_markdown("")
        with gui.add_folder("Open"):
            self.pick = gui.add_dropdown("Session", sui.session_names(ctx) or ("—",))
            self.open_btn = gui.add_button("Open session")
        with gui.add_folder("New session", expand_by_default=False):
            self.name = gui.add_text("Name", initial_value="")
            self.with_gt = gui.add_checkbox("Start from dataset GT", initial_value=True)
            self.folder = gui.add_dropdown("Dataset folder", sui.dataset_folders(ctx) or ("—",))
            self.from_folder = gui.add_button("Create from folder")
            self.upload = gui.add_upload_button("Create from zip…", mime_type="application/zip")
            self.scenario = gui.add_dropdown("Scenario", sui.scenario_names() or ("—",))
            self.seed = gui.add_number("Seed", initial_value=0, min=0, max=10**6, step=1)
            self.nframes = gui.add_number("Frames", initial_value=300, min=30, max=5000, step=10)
            self.synth = gui.add_button("Create synthetic")
        with gui.add_folder("Export ground truth", expand_by_default=False):
            self.fmt = gui.add_dropdown("Format", sui.EXPORT_FORMATS, initial_value=sui.EXPORT_FORMATS[0])
            self.export = gui.add_button("Export")
            # The last export stays here (what it covers, where it went) with its download button:
            # a toast with the link is easily missed.
            self.export_info = gui.add_markdown("")
            self.download = gui.add_button("Download", visible=False)
        self._last_export: sui.Export | None = None

        @self.open_btn.on_click
        @view.guarded("Cannot open session")
        def _(_) -> None:
            ctx.open_session(str(self.pick.value))

        @self.from_folder.on_click
        @view.guarded("Cannot create session")
        def _(_) -> None:
            name = sui.create_from_folder(ctx, self.name.value, str(self.folder.value), view.author, import_gt=self.with_gt.value)
            self._created(name)

        @view.guarded("Cannot import archive")
        def import_upload(filename: str, archive: Path) -> None:
            note = view.client.add_notification("Importing", filename, loading=True, with_close_button=False)
            try:
                name = sui.create_from_zip(ctx, self.name.value, filename, archive, view.author,
                                           import_gt=self.with_gt.value)
            finally:
                note.remove()
            self._created(name)

        # Received to disk under a size cap, not into memory (see app.web.zipimport).
        self.receiver = DiskUpload(self.upload, ctx.store.home, int(ctx.config.max_upload_mb * 2**20), import_upload,
                                   lambda why: view.notify_error("Upload refused", why))

        @self.synth.on_click
        @view.guarded("Cannot create session")
        def _(_) -> None:
            note = view.client.add_notification("Rendering scenario", str(self.scenario.value), loading=True, with_close_button=False)
            try:
                name = sui.create_synthetic(
                    ctx, self.name.value, str(self.scenario.value), int(self.seed.value), int(self.nframes.value), view.author,
                    import_gt=self.with_gt.value,
                )
            finally:
                note.remove()
            self._created(name)

        def export_failed(err: Exception) -> None:
            self.export_info.content = f"**Export refused** ({self.fmt.value}): {err}"
            self.download.visible = False

        @self.export.on_click
        @view.guarded("Export failed", on_error=export_failed)
        def _(_) -> None:
            done = sui.export_gt(ctx, str(self.fmt.value))
            self._last_export = done
            view.client.send_file_download(done.filename, done.data)
            # What the format could not hold (e.g. OTB/PTB have no occlusion flags) is said, not dropped.
            notes = "".join(f"  \nNote: {n}" for n in done.notes)
            self.export_info.content = (f"**Exported** `{done.filename}`: {done.summary}  \n"
                                        f"saved to `{short_path(str(done.path))}`{notes}")
            self.download.label = f"Download {done.filename}"
            self.download.visible = True
            view.notify("Exported", f"{done.filename}: {done.summary} (also saved to {done.path})"
                        + "".join(f". Note: {n}" for n in done.notes), colour="yellow" if done.notes else None)

        @self.download.on_click
        @view.guarded("Download failed")
        def _(_) -> None:
            done = self._last_export
            if done is None:
                raise ValueError("nothing exported yet")
            view.client.send_file_download(done.filename, done.data, save_immediately=True)

        self.on_session()

    def close(self) -> None:
        self.receiver.close()

    def _created(self, name: str) -> None:
        self.name.value = ""  # the next session gets its own name, not this one's again
        self.view.ctx.open_session(name)
        self.view.notify("Session created", name)

    def on_session(self) -> None:
        ctx = self.view.ctx
        names = self.sui.session_names(ctx) or ("—",)
        self.pick.options = names
        if ctx.session_name in names:
            self.pick.value = ctx.session_name
        seq = ctx.sequence
        where = f"`{short_path(str(seq.path))}`" if seq is not None else "—"
        header = f"Session **{ctx.session_name or '—'}** · {ctx.n_frames} frames · {where}"
        if ctx.sequence_problems:
            # The folder was edited since the session was made: the boxes may no longer sit on the target.
            said = "; ".join(ctx.sequence_problems)
            header += f"\n\n**Sequence changed since this session was made:** {said}"
            self.view.notify("Sequence changed", f"{ctx.session_name}: {said}", colour="yellow", seconds=12.0)
        self.current.content = header  # one update to the browser, not two


def short_path(path: str, keep: int = 44) -> str:
    """A long path as its last ``keep`` characters after an ellipsis: the panel is narrow, and the
    end of a path (the sequence folder's own name) is the part that tells sessions apart."""
    return path if len(path) <= keep else "…" + path[-(keep - 1):]
