//! The deviation panel under the 3D view: the colour bar of the signed deviation map in µm
//! and a histogram of the visible points' deviations, coloured by the same map.

use arch3d_engine::io::deviation_colour;

use crate::colour::Histogram;

/// Bins of the deviation histogram.
const HISTOGRAM_BINS: usize = 40;

/// Draws the colour bar and the histogram of `deviations_mm` (NaN where unmeasured), the map
/// saturating at ± `range` µm.
pub fn panel(ui: &mut egui::Ui, deviations_mm: &[f32], range: f32) {
    let size = ui.available_size();
    ui.allocate_ui_with_layout(size, egui::Layout::left_to_right(egui::Align::Min), |ui| {
        colour_bar(ui, range, size.y);
        let values: Vec<f32> = deviations_mm.iter().map(|d| 1e3 * d).collect();
        let h = Histogram::of(&values, -range, range, HISTOGRAM_BINS);
        let width = 2.0 * range / HISTOGRAM_BINS as f32;
        let bars: Vec<egui_plot::Bar> = h
            .counts
            .iter()
            .enumerate()
            .map(|(k, &c)| {
                let centre = h.centre(k);
                let rgb = crate::colour::rgba8(deviation_colour(centre, range));
                egui_plot::Bar::new(f64::from(centre), f64::from(c))
                    .width(f64::from(width))
                    .fill(egui::Color32::from_rgb(rgb[0], rgb[1], rgb[2]))
            })
            .collect();
        egui_plot::Plot::new("histogram")
            .height(size.y)
            .x_axis_label("signed deviation, µm")
            .y_axis_label("points")
            .allow_drag(false)
            .allow_zoom(false)
            .allow_scroll(false)
            .show(ui, |plot| {
                plot.bar_chart(egui_plot::BarChart::new("deviation", bars))
            });
    });
}

/// A vertical colour bar `height` points tall of the deviation map from −`range_um` to
/// +`range_um`, labelled in µm.
fn colour_bar(ui: &mut egui::Ui, range_um: f32, height: f32) {
    let height = height.max(60.0);
    let (rect, response) = ui.allocate_exact_size(egui::vec2(70.0, height), egui::Sense::hover());
    // Named for screen readers (and the UI tests).
    response.widget_info(|| {
        egui::WidgetInfo::labeled(
            egui::Role::Label,
            true,
            format!("deviation colour bar, -{range_um:.0} to +{range_um:.0} µm"),
        )
    });
    let bar = egui::Rect::from_min_size(
        rect.min + egui::vec2(4.0, 6.0),
        egui::vec2(18.0, height - 12.0),
    );
    let steps = 64;
    let painter = ui.painter();
    for s in 0..steps {
        // Top is +range.
        let t = 1.0 - (s as f32 + 0.5) / steps as f32;
        let rgb = crate::colour::rgba8(deviation_colour((2.0 * t - 1.0) * range_um, range_um));
        let y0 = bar.top() + bar.height() * s as f32 / steps as f32;
        let y1 = bar.top() + bar.height() * (s + 1) as f32 / steps as f32;
        painter.rect_filled(
            egui::Rect::from_min_max(
                egui::pos2(bar.left(), y0),
                egui::pos2(bar.right(), y1 + 0.5),
            ),
            0.0,
            egui::Color32::from_rgb(rgb[0], rgb[1], rgb[2]),
        );
    }
    let text = ui.visuals().text_color();
    for (frac, value) in [(0.0, range_um), (0.5, 0.0), (1.0, -range_um)] {
        painter.text(
            egui::pos2(bar.right() + 4.0, bar.top() + frac * bar.height()),
            egui::Align2::LEFT_CENTER,
            format!("{value:+.0} µm"),
            egui::FontId::proportional(11.0),
            text,
        );
    }
}
