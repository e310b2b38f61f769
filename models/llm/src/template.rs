//! Chat templates: how a model file wants a conversation laid out.

/// How the file wants a conversation laid out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChatTemplate {
    /// `<|im_start|>role\ncontent<|im_end|>\n` (SmolLM2, Qwen).
    ChatMl,
    /// `<|start_header_id|>role<|end_header_id|>\n\ncontent<|eot_id|>` (Llama 3).
    Llama3,
}

impl ChatTemplate {
    /// Recognises the template the GGUF declares (`tokenizer.chat_template`).
    pub fn detect(template: Option<&str>) -> Option<ChatTemplate> {
        let t = template.unwrap_or("<|im_start|>");
        if t.contains("<|start_header_id|>") {
            Some(ChatTemplate::Llama3)
        } else if t.contains("<|im_start|>") {
            Some(ChatTemplate::ChatMl)
        } else {
            None
        }
    }

    /// A system + user turn, opened for the assistant's answer.
    pub fn prompt(self, system: &str, user: &str) -> String {
        format!("{}{}", self.system(system), self.user(user))
    }

    /// The opening of a conversation with its system message.
    pub fn system(self, system: &str) -> String {
        match self {
            ChatTemplate::ChatMl => format!("<|im_start|>system\n{system}<|im_end|>\n"),
            ChatTemplate::Llama3 => format!(
                "<|begin_of_text|><|start_header_id|>system<|end_header_id|>\n\n{system}<|eot_id|>"
            ),
        }
    }

    /// A user turn, followed by the opening of the assistant's answer.
    pub fn user(self, user: &str) -> String {
        format!("{}{user}{}", self.user_opening(), self.user_closing())
    }

    /// What comes before a user's words: a cached prompt prefix can end with it, so the
    /// per-call text starts with the words themselves.
    pub fn user_opening(self) -> &'static str {
        match self {
            ChatTemplate::ChatMl => "<|im_start|>user\n",
            ChatTemplate::Llama3 => "<|start_header_id|>user<|end_header_id|>\n\n",
        }
    }

    /// The end of a user turn and the opening of the assistant's answer.
    pub fn user_closing(self) -> &'static str {
        match self {
            ChatTemplate::ChatMl => "<|im_end|>\n<|im_start|>assistant\n",
            ChatTemplate::Llama3 => "<|eot_id|><|start_header_id|>assistant<|end_header_id|>\n\n",
        }
    }

    /// The rest of an assistant turn opened by [`ChatTemplate::user`].
    pub fn assistant(self, answer: &str) -> String {
        format!(
            "{answer}{}{}",
            self.end_of_turn(),
            match self {
                ChatTemplate::ChatMl => "\n",
                ChatTemplate::Llama3 => "",
            }
        )
    }

    /// The token text that ends an assistant turn.
    pub fn end_of_turn(self) -> &'static str {
        match self {
            ChatTemplate::ChatMl => "<|im_end|>",
            ChatTemplate::Llama3 => "<|eot_id|>",
        }
    }
}
