//! The window's events (winit): keys held over frames, mouse look and drag,
//! double clicks, the wheel, resizes and redraws, turned into the viewer's
//! actions on [`App`].

use std::time::{Duration, Instant};

use winit::application::ApplicationHandler;
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::ActiveEventLoop;
use winit::keyboard::PhysicalKey;
use winit::window::WindowId;

use super::App;
use crate::view::script::action;

impl ApplicationHandler for App<'_> {
    fn resumed(&mut self, event_loop: &ActiveEventLoop) {
        if self.session.is_none() {
            if let Err(e) = self.start(event_loop) {
                self.fail(event_loop, e);
            }
        }
    }

    fn window_event(&mut self, event_loop: &ActiveEventLoop, _: WindowId, event: WindowEvent) {
        let result = match event {
            WindowEvent::CloseRequested => {
                event_loop.exit();
                Ok(())
            }
            WindowEvent::Resized(size) => {
                if let Some(s) = &mut self.session {
                    if size.width > 0 && size.height > 0 {
                        s.config.width = size.width;
                        s.config.height = size.height;
                        s.surface.configure(s.ctx.device(), &s.config);
                    }
                }
                Ok(())
            }
            WindowEvent::KeyboardInput { event, .. } => {
                let PhysicalKey::Code(code) = event.physical_key else {
                    return;
                };
                let Some(a) = action(&format!("{code:?}")) else {
                    return;
                };
                match event.state {
                    ElementState::Pressed => {
                        let first = self.held.insert(a);
                        if first && !event.repeat {
                            self.press(a, 0.0, event_loop)
                        } else {
                            Ok(())
                        }
                    }
                    ElementState::Released => {
                        self.held.remove(&a);
                        Ok(())
                    }
                }
            }
            WindowEvent::CursorMoved { position, .. } => {
                let (x, y) = (position.x, position.y);
                if self.dragging {
                    self.controller.look(x - self.cursor.0, y - self.cursor.1);
                    self.playing = None;
                }
                self.cursor = (x, y);
                Ok(())
            }
            WindowEvent::MouseInput {
                state,
                button: MouseButton::Left,
                ..
            } => {
                self.dragging = state == ElementState::Pressed;
                if state == ElementState::Pressed {
                    let now = Instant::now();
                    let double = self.last_click.is_some_and(|(t, (x, y))| {
                        now - t < Duration::from_millis(400)
                            && (x - self.cursor.0).abs() + (y - self.cursor.1).abs() < 6.0
                    });
                    self.last_click = Some((now, self.cursor));
                    if double {
                        self.last_click = None;
                        self.double_click(self.cursor.0, self.cursor.1)
                    } else {
                        Ok(())
                    }
                } else {
                    Ok(())
                }
            }
            WindowEvent::MouseWheel { delta, .. } => {
                let steps = match delta {
                    MouseScrollDelta::LineDelta(_, y) => y as f64,
                    MouseScrollDelta::PixelDelta(p) => p.y / 40.0,
                };
                self.scroll(steps);
                Ok(())
            }
            WindowEvent::RedrawRequested => self.frame(),
            _ => Ok(()),
        };
        if let Err(e) = result {
            self.fail(event_loop, e);
        }
    }

    fn about_to_wait(&mut self, event_loop: &ActiveEventLoop) {
        // Scripted inputs run one per frame, after the frame before them was drawn.
        if self.waiting > 0 {
            self.waiting -= 1;
        } else if let Some(step) = self.script.pop_front() {
            if let Err(e) = self.run_step(step, event_loop) {
                self.fail(event_loop, e);
                return;
            }
        }
        if let Some(s) = &self.session {
            s.window.request_redraw();
        }
    }
}
