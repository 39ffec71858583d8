//! The remote controller as an operator: button chords to mode requests.
//!
//! Every chord holds L2, so a thumb resting on a face button or a stick click does nothing:
//!
//! | chord | request |
//! |---|---|
//! | L2 + A | stand up (Passive → StandUp; Running follows once standing) |
//! | L2 + B | damping, from any mode (the operator's stop) |
//! | L2 + X | passive (from Damping: motors limp) |
//!
//! A request is made once, when its chord becomes pressed (edge, not level), so holding the
//! buttons does not repeat it. The chords follow the Unitree deploy tools' habit of an L2
//! modifier; the mapping lives here only.

use crate::supervisor::Mode;
use dribble_hal::RemoteInput;
use dribble_hal::types::button;

/// The chords, in the order they are checked (damping first: it wins a mash of buttons).
const CHORDS: [(u16, Mode); 3] = [
    (button::L2 | button::B, Mode::Damping),
    (button::L2 | button::A, Mode::StandUp),
    (button::L2 | button::X, Mode::Passive),
];

/// Edge detection over the remote's buttons.
#[derive(Clone, Copy, Debug, Default)]
pub struct RemoteOperator {
    held: u16,
}

impl RemoteOperator {
    /// The mode the operator asks for with `input`, if a chord was just pressed.
    pub fn request(&mut self, input: &RemoteInput) -> Option<Mode> {
        let pressed = |buttons: u16, chord: u16| buttons & chord == chord;
        let request = CHORDS
            .iter()
            .find(|&&(chord, _)| pressed(input.buttons, chord) && !pressed(self.held, chord))
            .map(|&(_, mode)| mode);
        self.held = input.buttons;
        request
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(buttons: u16) -> RemoteInput {
        RemoteInput {
            buttons,
            ..RemoteInput::default()
        }
    }

    #[test]
    fn a_chord_requests_once_when_pressed() {
        let mut remote = RemoteOperator::default();
        assert_eq!(remote.request(&input(button::A)), None);
        assert_eq!(
            remote.request(&input(button::A | button::L2)),
            Some(Mode::StandUp)
        );
        assert_eq!(remote.request(&input(button::A | button::L2)), None);
        assert_eq!(remote.request(&input(button::L2)), None);
        assert_eq!(
            remote.request(&input(button::L2 | button::B | button::A)),
            Some(Mode::Damping)
        );
        assert_eq!(remote.request(&input(0)), None);
        assert_eq!(
            remote.request(&input(button::L2 | button::X)),
            Some(Mode::Passive)
        );
    }
}
