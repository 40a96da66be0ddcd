#include "task_pool.hpp"

#include <utility>

namespace sasl {

TaskPool::TaskPool(int threads) {
  for (int i = 1; i < threads; ++i) workers_.emplace_back([this] { work(); });
}

TaskPool::~TaskPool() {
  try {
    wait();
  } catch (...) {
    // a task's error nobody waited for: dropped, the pool is going away
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_all();
  for (std::thread& t : workers_) t.join();
}

void TaskPool::submit(std::function<void()> task) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    queue_.push_back({std::move(task), nullptr});
  }
  wake_.notify_one();
}

// Runs one task taken off the queue, with the lock released meanwhile.
void TaskPool::run(Task& task, std::unique_lock<std::mutex>& lock) {
  ++running_;
  lock.unlock();
  std::exception_ptr error;
  try {
    task.fn();
  } catch (...) {
    error = std::current_exception();
  }
  task.fn = nullptr;  // release what the task holds before reporting it done
  lock.lock();
  std::exception_ptr& slot = task.urgent_left ? urgent_error_ : error_;
  if (error && !slot) slot = error;
  if (task.urgent_left) --*task.urgent_left;
  --running_;
  idle_.notify_all();
}

void TaskPool::work() {
  std::unique_lock<std::mutex> lock(mutex_);
  for (;;) {
    wake_.wait(lock, [this] { return stopping_ || !queue_.empty(); });
    if (queue_.empty()) return;  // stopping, nothing left
    Task task = std::move(queue_.front());
    queue_.pop_front();
    run(task, lock);
  }
}

void TaskPool::wait() {
  std::unique_lock<std::mutex> lock(mutex_);
  for (;;) {
    if (!queue_.empty()) {
      Task task = std::move(queue_.front());
      queue_.pop_front();
      run(task, lock);
      continue;
    }
    if (running_ == 0) break;
    idle_.wait(lock, [this] { return running_ == 0 || !queue_.empty(); });
  }
  if (error_) {
    std::exception_ptr error = std::exchange(error_, nullptr);
    std::rethrow_exception(error);
  }
}

void TaskPool::run_urgent(std::vector<std::function<void()>>& tasks) {
  if (tasks.empty()) return;
  int left = static_cast<int>(tasks.size());
  std::unique_lock<std::mutex> lock(mutex_);
  for (auto it = tasks.rbegin(); it != tasks.rend(); ++it) queue_.push_front({std::move(*it), &left});
  wake_.notify_all();
  // Take this call's tasks while they are queued (they are at the front), then wait for the rest.
  while (left > 0) {
    if (!queue_.empty() && queue_.front().urgent_left == &left) {
      Task task = std::move(queue_.front());
      queue_.pop_front();
      run(task, lock);
      continue;
    }
    idle_.wait(lock, [&] { return left == 0 || (!queue_.empty() && queue_.front().urgent_left == &left); });
  }
  if (urgent_error_) std::rethrow_exception(std::exchange(urgent_error_, nullptr));
}

}  // namespace sasl
